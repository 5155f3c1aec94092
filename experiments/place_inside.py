"""Place inside: ``python -m experiments.place_inside [--algo ...] [--preset cpu] [key=value ...]``.

The same options, presets, run directory and resume behaviour as ``experiments.relocate``
(``runs/place_inside-<algo>-<preset>/``). Demos: synthetic human demos translated with the task's
rules by default (``experiments.translate.TASK_RULES``: frame alignment, hindsight site, release),
or a robot-demo ``.npz`` via ``--demos FILE`` (``python -m experiments.translate --task place_inside``).
"""

from __future__ import annotations

import sys

from experiments import relocate


def main(argv=None) -> dict:
    return relocate.main(argv, task="place_inside", doc=__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
