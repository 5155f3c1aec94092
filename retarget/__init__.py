"""Demonstration translation: human hand keypoints -> robot joint trajectories -> robot actions.

Public entry points (see each module for details):

* :func:`retarget.pipeline.retarget_batch` / :func:`retarget.pipeline.retarget_sequence` --
  batched Levenberg-Marquardt TSV retargeting (``retarget.solver``), objectives as data
  (``retarget.objectives``, ``retarget.robots``), jnp forward kinematics (``retarget.kinematics``).
* :func:`retarget.pipeline.estimate_actions` -- minimum-jerk fit (``retarget.spline``), MJX inverse
  dynamics and actuator inversion (``retarget.actions``).
* :func:`retarget.config.default_config` -- every setting, with its source.
"""

from retarget.config import ActionConfig, RetargetConfig, SolverConfig, default_config
from retarget.pipeline import estimate_actions, retarget_batch, retarget_sequence

__all__ = [
    "ActionConfig",
    "RetargetConfig",
    "SolverConfig",
    "default_config",
    "estimate_actions",
    "retarget_batch",
    "retarget_sequence",
]
