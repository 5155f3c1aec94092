"""Runs the test suite with each ``tests/test_*.py`` file in a fresh ``python -m pytest`` process.

    python tests/run.py                 # the whole suite (what CI runs)
    python tests/run.py -j 1            # one file at a time
    python tests/run.py -k mug -x       # other arguments go to every pytest call

One process per file because a single ~20-minute process on 2 cores crashed inside XLA's CPU
compiler late in the run (a segfault in backend compilation, at different tests each time and
never in a fresh process). Two files run at once by default: most of a file's time is tracing
and compiling, which keep one core busy, so a second file fills the other core of a 2-core
machine. The longest files start first so the run does not end on one of them alone. Each
file's output is printed when it ends, whole. The processes share one compilation cache
directory, made fresh for the run unless JAX_COMPILATION_CACHE_DIR names one (set it empty for
no cache), so a program one file compiled the next one loads (on 2 cores the suite loads 30
programs and saves 170-230 s of compiling). Prints a summary of every file and exits non-zero if
any failed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The files that take longest (measured on 2 cores: 430, 260, 220, 445, 125 and 110 s one at a
# time), started first.
LONGEST = ("test_translate.py", "test_envs_pour_place.py", "test_envs.py", "test_experiments.py",
           "test_notebook.py", "test_retarget_solver.py", "test_algos_learning.py", "test_human_synthetic.py")
# A file starts after the one named here ends: test_experiments then loads the translation
# programs that test_translate compiled (about 2 minutes of compiling) instead of compiling
# them beside it.
AFTER = {"test_experiments.py": "test_translate.py"}


def _order(files: list[Path]) -> list[Path]:
    rank = {name: i for i, name in enumerate(LONGEST)}
    return sorted(files, key=lambda f: (rank.get(f.name, len(LONGEST)), f.name))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(allow_abbrev=False, add_help=False)
    parser.add_argument("-j", "--jobs", type=int, default=2, help="test files run at once")
    args, pytest_args = parser.parse_known_args(argv)
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be at least 1, got {args.jobs}")
    files = sorted(Path(__file__).resolve().parent.glob("test_*.py"))
    names = {f.name for f in files}
    results: dict[str, tuple[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="dexmv-jax-tests-") as tmp:
        env = {"JAX_COMPILATION_CACHE_DIR": str(Path(tmp) / "jax-cache"),
               # programs that compile faster than this load no faster than they compile
               "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "1.0", **os.environ}
        pending, running = _order(files), []
        while pending or running:
            while len(running) < args.jobs:
                ready = [f for f in pending if AFTER.get(f.name) not in names or AFTER[f.name] in results]
                if not ready:
                    break
                f = ready[0]
                pending.remove(f)
                log = open(Path(tmp) / f"{f.stem}.log", "w+")
                proc = subprocess.Popen([sys.executable, "-m", "pytest", str(f), *pytest_args], env=env,
                                        stdout=log, stderr=subprocess.STDOUT)
                running.append((f, proc, log, time.perf_counter()))
            time.sleep(0.5)
            for item in [r for r in running if r[1].poll() is not None]:
                f, proc, log, t0 = item
                running.remove(item)
                log.seek(0)
                sys.stdout.write(log.read())
                log.close()
                # 5: no tests collected (e.g. every test deselected by -k): not a failure
                status = "passed" if proc.returncode in (0, 5) else f"FAILED (exit {proc.returncode})"
                results[f.name] = (status, time.perf_counter() - t0)
                print(f"--- {f.name}: {status} in {results[f.name][1]:.1f} s", flush=True)
    width = max(len(f.name) for f in files)
    print("\n" + "\n".join(f"{f.name:<{width}}  {results[f.name][0]:<18} {results[f.name][1]:7.1f} s"
                           for f in files))
    failed = [f.name for f in files if results[f.name][0] != "passed"]
    summary = f"{len(files) - len(failed)} of {len(files)} test files passed"
    print(summary + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
