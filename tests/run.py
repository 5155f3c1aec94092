"""Runs the test suite with each ``tests/test_*.py`` file in a fresh ``python -m pytest`` process.

    python tests/run.py                 # the whole suite (what CI runs)
    python tests/run.py -k mug -x       # extra arguments go to every pytest call

One process per file because a single ~20-minute process on 2 cores crashed inside XLA's CPU
compiler late in the run (a segfault in backend compilation, at different tests each time and
never in a fresh process). Prints a summary of every file and exits non-zero if any failed.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    files = sorted(Path(__file__).resolve().parent.glob("test_*.py"))
    rows = []
    for f in files:
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, "-m", "pytest", str(f), *argv])
        # 5: no tests collected (e.g. every test deselected by -k): not a failure
        rows.append((f.name, "passed" if rc in (0, 5) else f"FAILED (exit {rc})", time.perf_counter() - t0))
    width = max(len(r[0]) for r in rows)
    print("\n" + "\n".join(f"{name:<{width}}  {status:<18} {secs:7.1f} s" for name, status, secs in rows))
    failed = [r[0] for r in rows if r[1] != "passed"]
    summary = f"{len(rows) - len(failed)} of {len(rows)} test files passed"
    print(summary + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
