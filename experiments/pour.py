"""Pour: ``python -m experiments.pour [--algo trpo|dapg|soil|gail|bc] [--preset cpu] [key=value ...]``.

The same options, presets, run directory and resume behaviour as ``experiments.relocate``
(``runs/pour-<algo>-<preset>/``). Demos: synthetic human demos translated with the task's
rules by default (``experiments.translate.TASK_RULES``: frame alignment, hindsight site, release),
or a robot-demo ``.npz`` via ``--demos FILE`` (``python -m experiments.translate --task pour``).
"""

from __future__ import annotations

import sys

from experiments import relocate


def main(argv=None) -> dict:
    return relocate.main(argv, task="pour", doc=__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
