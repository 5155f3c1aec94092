"""Shared test set-up: JAX on CPU, headless GL, a compilation cache shared by the suite's processes,
../shared."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"

# MJX compiles take 25-60 s on a 2-core CPU. tests/run.py gives every test file's process (and
# the notebook's kernel) one compilation cache directory through JAX_COMPILATION_CACHE_DIR, so a
# program one file compiled (the retargeting solve, the demo generator, the MJX inverse
# dynamics) loads in the next instead of compiling again. Programs that call the native physics
# back through jax.pure_callback are not cached: jax keeps no entries with host callbacks.
_CACHE_DIR = jax.config.jax_compilation_cache_dir

_COMPILE = {"compile_s": 0.0, "trace_s": 0.0, "saved_s": 0.0, "hits": 0}


def _on_duration(event: str, secs: float, **_) -> None:
    if event == "/jax/core/compile/backend_compile_duration":
        _COMPILE["compile_s"] += secs
    elif event == "/jax/core/compile/jaxpr_trace_duration":
        _COMPILE["trace_s"] += secs
    elif event == "/jax/compilation_cache/compile_time_saved_sec":
        _COMPILE["saved_s"] += secs
        _COMPILE["hits"] += 1


jax.monitoring.register_event_duration_secs_listener(_on_duration)


def pytest_terminal_summary(terminalreporter):
    """One line on where the time went: compiling (a cache hit counts its load) and tracing."""
    c = _COMPILE
    line = f"jax: backend compile {c['compile_s']:.1f} s, tracing {c['trace_s']:.1f} s"
    if _CACHE_DIR:
        line += f"; compilation cache: {c['hits']} programs loaded, {c['saved_s']:.1f} s of compiling saved"
    terminalreporter.write_line(line)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``../shared`` beside the project; tests that need it skip when it is absent."""
    if not SHARED.is_dir():
        pytest.skip("../shared is not present")
    return SHARED


def pytest_collection_modifyitems(session, config, items):
    """Runs the translation tests first.

    Late in a full run (after ~250 tests in one process) compiling their MJX inverse dynamics
    segfaulted inside XLA's compiler, reproducibly, while the same tests pass in a fresh
    process; early in the run they compile like everywhere else.
    """
    items.sort(key=lambda item: 0 if item.fspath.basename == "test_translate.py" else 1)
