"""Shared test set-up: JAX on CPU, headless GL, an opt-in compilation cache, ../shared."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"

# MJX compiles take 25-60 s on a 2-core CPU: DEXMV_JAX_CACHE=1 keeps compiled programs in
# .cache/jax for faster reruns. Off by default: writing that cache aborted the process once
# (inside jax's put_executable_and_time), and a fresh CI clone gains little from it.
if os.environ.get("DEXMV_JAX_CACHE") == "1":
    jax.config.update("jax_compilation_cache_dir", str(ROOT / ".cache" / "jax"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)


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
