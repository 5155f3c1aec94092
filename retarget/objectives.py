"""Retargeting objectives as data: which robot link pairs match which human keypoint pairs.

An :class:`Objective` is a list of vectors. Vector ``i`` runs on the robot from
``origins[i]`` to ``tasks[i]`` and on the human from keypoint ``human_origins[i]`` to
``human_tasks[i]``; an origin of ``None`` / ``-1`` means the world origin, i.e. an absolute
position. The solver minimises ``mean_i SmoothL1_delta(|robot_i(q) - s * human_i|)`` with
``s`` the human-to-robot scaling when ``scaled`` is true (1 otherwise).

Objectives (``OBJECTIVES``):
  * ``vector``: the paper's 10 task-space vectors, palm -> 5 finger tips and palm -> 5 middle
    phalanges (DexMV paper; dex-retargeting ``VectorOptimizer`` with human origin 0 and tasks
    [4, 8, 12, 16, 20, 2, 6, 10, 14, 18]).
  * ``fingertip``: palm -> 5 finger tips (the paper's baseline objective).
  * ``position``: absolute palm + 5 middle phalanx positions, unscaled (what DexMV's public
    code did, ``retargeting_optimizer.py``, human [0, 2, 6, 10, 14, 18]).
"""

from __future__ import annotations

import dataclasses

from retarget.robots import HUMAN_MIDDLES, HUMAN_TIPS, HUMAN_WRIST, Link, RobotSpec


@dataclasses.dataclass(frozen=True)
class Objective:
    """A retargeting objective: robot vectors matched to (scaled) human vectors.

    Attributes:
      name: objective name.
      origins: robot origin link of each vector, ``None`` for the world origin.
      tasks: robot task link of each vector.
      human_origins: human keypoint index of each origin, -1 for the world origin.
      human_tasks: human keypoint index of each task point.
      scaled: whether the human vectors are multiplied by the config's scaling.
    """

    name: str
    origins: tuple[Link | None, ...]
    tasks: tuple[Link, ...]
    human_origins: tuple[int, ...]
    human_tasks: tuple[int, ...]
    scaled: bool

    def __post_init__(self):
        n = len(self.tasks)
        if not (len(self.origins) == len(self.human_origins) == len(self.human_tasks) == n):
            raise ValueError(f"objective {self.name!r}: all four link/keypoint lists need {n} entries")
        for o, h in zip(self.origins, self.human_origins):
            if (o is None) != (h < 0):
                raise ValueError(f"objective {self.name!r}: world origins must match on both sides")
        for h in self.human_origins + self.human_tasks:
            if not -1 <= h < 21:
                raise ValueError(f"objective {self.name!r}: human keypoint {h} outside 0..20")

    @property
    def num_vectors(self) -> int:
        return len(self.tasks)


OBJECTIVES = ("vector", "fingertip", "position")


def make_objective(name: str, robot: RobotSpec) -> Objective:
    """Builds the named objective for ``robot``.

    Raises:
      ValueError: for an unknown name (the message lists the valid ones).
    """
    palm = Link(robot.palm)
    if name == "vector":
        tasks = robot.tips + robot.middles
        return Objective(name, (palm,) * 10, tasks, (HUMAN_WRIST,) * 10, HUMAN_TIPS + HUMAN_MIDDLES, True)
    if name == "fingertip":
        return Objective(name, (palm,) * 5, robot.tips, (HUMAN_WRIST,) * 5, HUMAN_TIPS, True)
    if name == "position":
        tasks = (palm,) + robot.middles
        return Objective(name, (None,) * 6, tasks, (-1,) * 6, (HUMAN_WRIST,) + HUMAN_MIDDLES, False)
    raise ValueError(f"unknown objective {name!r}; valid objectives: {list(OBJECTIVES)}")
