"""Configuration of demonstration translation (retargeting and action estimation).

``default_config()`` returns the defaults; change fields with the project's one override syntax
(``dexmv_jax.config.apply_overrides(cfg, ["alpha=0", "solver.max_iters=20"])``).

Sources of the defaults:
  * objective ``vector``, 10 task-space vectors: DexMV paper (ECCV 2022), dex-retargeting.
  * ``scaling`` 1.2: dex-retargeting's config for the Shadow hand, which Adroit copies in size.
  * ``huber_delta`` 0.02 m: dex-retargeting ``VectorOptimizer`` (SmoothL1 with beta = delta on
    the per-vector distance, averaged over vectors).
  * ``alpha`` 8e-3: the paper's temporal weight. DexMV's code used 1e-3 and added it only to the
    gradient; here ``alpha * |q_t - q_{t-1}|^2`` is a term of the objective itself.
  * ``wrist_pos_weight`` / ``wrist_rot_weight``: ours. 100 m^-2 makes a 1 cm palm offset cost
    4x a 1 cm error on every TSV; 0.05 on ``|R - R*|_F^2 ~ 2 theta^2`` equals dex-retargeting's
    DexPilot wrist term ``0.1 * theta^2``.
  * ``control_dt`` 0.01 s: the env's 100 Hz control rate (5 x 0.002 s physics steps).
  * ``force_terms``: see ``retarget.actions``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Levenberg-Marquardt settings (fixed iteration budget per frame).

    Attributes:
      max_iters: iteration budget of every frame after the first (warm-started).
      first_frame_iters: budget of the first frame, which starts from the q0 heuristic.
      damping: initial Levenberg-Marquardt damping (relative to diag of the Gauss-Newton matrix).
      damping_up: factor applied to the damping after a rejected step.
      damping_down: factor applied after an accepted step.
      ftol: converged when an accepted step decreased ``f`` by less than ``ftol * f`` (or the
        Gauss-Newton model predicts less). 1e-4 relative is tighter than the SLSQP baseline's
        ``ftol_abs`` 1e-6 on objectives of 1e-3..1e-2.
      ftol_abs: absolute floor of that decrease (exact fits reach float32 noise, ~1e-12).
      step_tol: converged when the largest accepted joint step is below this (rad or m).
      grad_tol: converged when the largest projected gradient entry is below this.
    """

    max_iters: int = 12
    first_frame_iters: int = 60
    damping: float = 1e-3
    damping_up: float = 4.0
    damping_down: float = 0.3
    ftol: float = 1e-4
    ftol_abs: float = 1e-10
    step_tol: float = 1e-5
    grad_tol: float = 1e-8


@dataclasses.dataclass(frozen=True)
class ActionConfig:
    """Action estimation settings.

    Attributes:
      control_dt: control period of the env (s); q(t) is resampled to this rate.
      force_terms: which inverse-dynamics terms the actuators must produce:
        ``rigid_body`` = M qacc + bias - passive (gravity/Coriolis kept, contact and limit
        constraint forces dropped); ``dexmv`` = M qacc - passive (DexMV: also drops gravity).
    """

    control_dt: float = 0.01
    force_terms: Literal["rigid_body", "dexmv"] = "rigid_body"


@dataclasses.dataclass(frozen=True)
class RetargetConfig:
    """Retargeting objective, solver and action-estimation settings.

    Attributes:
      robot: robot spec name (``retarget.robots.ROBOTS``).
      objective: ``vector`` | ``fingertip`` | ``position`` (``retarget.objectives``).
      scaling: human-to-robot length scaling of the TSVs (not applied to ``position``).
      huber_delta: SmoothL1 / Huber transition distance (m).
      alpha: weight of the temporal term ``alpha * |q_t - q_{t-1}|^2`` (rad^-2).
      wrist_pos_weight: weight of ``|p_palm - p_wrist|^2`` when a wrist trajectory is given (m^-2).
      wrist_rot_weight: weight of ``|R_palm - R_wrist|_F^2`` when a wrist trajectory is given.
      fixed_arm_qpos: the arm joints of hand-only tracks (no wrist trajectory).
      init: q0 of the first frame: ``heuristic`` (MANO-frame projection when joint frames are
        given, keypoint bone angles otherwise) or ``zero`` (0 clipped into the limits).
      coupling_tol: a limited fixed tendon over two joints whose range is narrower than this (m)
        is an exact coupling (Adroit's distal J0 follows J1); wider ones are limits.
      solver: Levenberg-Marquardt settings.
      actions: action estimation settings.
    """

    robot: str = "adroit"
    objective: Literal["vector", "fingertip", "position"] = "vector"
    scaling: float = 1.2
    huber_delta: float = 0.02
    alpha: float = 8e-3
    wrist_pos_weight: float = 100.0
    wrist_rot_weight: float = 0.05
    fixed_arm_qpos: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    init: Literal["heuristic", "zero"] = "heuristic"
    coupling_tol: float = 0.005
    solver: SolverConfig = SolverConfig()
    actions: ActionConfig = ActionConfig()

    def __post_init__(self):
        if self.scaling <= 0 or self.huber_delta <= 0:
            raise ValueError("scaling and huber_delta must be positive")
        if self.alpha < 0 or self.wrist_pos_weight < 0 or self.wrist_rot_weight < 0:
            raise ValueError("alpha and the wrist weights must be >= 0")
        if self.solver.max_iters < 1 or self.solver.first_frame_iters < 1:
            raise ValueError("solver.max_iters and solver.first_frame_iters must be >= 1")
        if self.actions.control_dt <= 0:
            raise ValueError("actions.control_dt must be positive")


def default_config() -> RetargetConfig:
    """The defaults (sources in the module docstring)."""
    return RetargetConfig()
