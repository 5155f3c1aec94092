"""Pour: ``python -m experiments.pour [--algo trpo|dapg|soil|gail|bc] [--preset cpu] [key=value ...]``.

The same options, presets, run directory and resume behaviour as ``experiments.relocate``
(``runs/pour-<algo>-<preset>/``). Demos: a robot-demo ``.npz`` via ``--demos FILE``; the
synthetic human-demo route translates relocate demos only so far, so the demo-based algorithms
need ``--demos`` here, while ``--algo trpo`` needs none.
"""

from __future__ import annotations

import sys

from experiments import relocate


def main(argv=None) -> dict:
    return relocate.main(argv, task="pour", doc=__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
