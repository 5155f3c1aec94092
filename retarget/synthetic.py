"""Synthetic demonstrations made from the robot itself (default tests and benchmarks).

Random smooth joint trajectories inside the limits (:func:`random_smooth_z`), the solver targets
they produce (:func:`robot_targets`), and "human" keypoints read off the robot links that play
the 21 keypoints, shrunk by the human-to-robot scaling (:func:`robot_keypoints`), so that a
perfect retargeter recovers the motion exactly.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from retarget import spline
from retarget.kinematics import build_tree, forward_kinematics
from retarget.problem import FrameTargets, RetargetProblem
from retarget.robots import RobotSpec


def random_smooth_z(
    problem: RetargetProblem, key: jax.Array, batch: int, frames: int, knots: int = 4, margin: float = 0.02
) -> jax.Array:
    """Random smooth free-variable trajectories ``[batch, frames, nz]`` inside the limits.

    Minimum-jerk splines through ``knots`` uniform random via points (``margin`` inside every
    finite limit; unbounded variables in +-0.5; held variables stay held).
    """
    lo = np.asarray(problem.space.lower, np.float64)
    hi = np.asarray(problem.space.upper, np.float64)
    held = hi <= lo
    lo_s = np.where(np.isfinite(lo), lo + margin, -0.5)
    hi_s = np.where(np.isfinite(hi), hi - margin, 0.5)
    lo_s, hi_s = np.minimum(lo_s, hi_s), np.maximum(lo_s, hi_s)
    via = jax.random.uniform(key, (batch, knots, lo.shape[0]), minval=lo_s, maxval=hi_s)
    via = jnp.where(jnp.asarray(held), jnp.asarray(lo, jnp.float32), via)
    times = jnp.linspace(0.0, 1.0, knots)
    t = jnp.linspace(0.0, 1.0, frames)
    traj = jax.vmap(lambda v: spline.evaluate(spline.fit_min_jerk(times, v), t)[0])(via)
    # a min-jerk spline can overshoot its via points slightly: keep it inside the limits
    return jnp.clip(traj, problem.space.lower, problem.space.upper)


def robot_targets(problem: RetargetProblem, z: jax.Array) -> FrameTargets:
    """Targets ``[..., ]`` that the robot meets exactly at free variables ``z`` ``[..., nz]``."""

    def one(zz):
        fk = forward_kinematics(problem.tree, problem.space.to_q(zz))
        task = np.asarray(problem.task_points)
        origin = np.asarray(problem.origin_points)
        base = jnp.where(jnp.asarray(origin >= 0)[:, None], fk.points[np.maximum(origin, 0)], 0.0)
        return FrameTargets(fk.points[task] - base, fk.points[problem.palm_point], fk.xmat[problem.palm_body])

    flat = z.reshape(-1, z.shape[-1])
    out = jax.vmap(one)(flat)
    return jax.tree_util.tree_map(lambda x: x.reshape(z.shape[:-1] + x.shape[1:]), out)


def robot_keypoints(mj_model: mujoco.MjModel, robot: RobotSpec, q: jax.Array, scaling: float = 1.0) -> jax.Array:
    """Keypoints ``[..., 21, 3]`` (world) of the robot links that play the human keypoints.

    With ``scaling`` s, every keypoint is moved to ``wrist + (p - wrist) / s``, the human hand
    that the retargeter's scaling maps back onto this robot pose.
    """
    tree = build_tree(mj_model, robot.joints, robot.keypoint_links)
    flat = q.reshape(-1, q.shape[-1])
    pts = jax.vmap(lambda qq: forward_kinematics(tree, qq).points)(flat)
    pts = pts[:, [tree.point_index(l) for l in robot.keypoint_links]]
    pts = pts[:, :1] + (pts - pts[:, :1]) / scaling
    return pts.reshape(q.shape[:-1] + (21, 3))
