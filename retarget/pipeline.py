"""Demonstration translation entry points: keypoints -> robot joints -> robot actions.

``retarget_batch`` / ``retarget_sequence``: human keypoints (plus optional MANO-style joint
frames and a validity mask) to robot joint trajectories with a per-frame ``SolveInfo``.
``estimate_actions``: robot joint trajectories at the video rate to 100 Hz states and normalised
actions (minimum-jerk fit, ``mjx.inverse``, actuator inversion).

Everything takes arrays and an ``mujoco.MjModel``; the first ``len(robot.joints)`` joints of the
model's robot (by name) are ``q``. Jitted pieces are compiled once per shape and reused.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from retarget import actions as act
from retarget import spline
from retarget.config import RetargetConfig, default_config
from retarget.init import initial_q
from retarget.kinematics import joint_ids
from retarget.problem import RetargetProblem, build_problem, human_targets
from retarget.robots import get_robot
from retarget.solver import SolveInfo, solve_batch


def _check_keypoints(keypoints: np.ndarray, mask: np.ndarray) -> None:
    if keypoints.ndim != 4 or keypoints.shape[-2:] != (21, 3):
        raise ValueError(f"keypoints must be [B, T, 21, 3] (OpenPose order, metres), got {keypoints.shape}")
    if mask.shape != keypoints.shape[:2]:
        raise ValueError(f"mask must be [B, T] = {keypoints.shape[:2]}, got {mask.shape}")
    bad = ~np.isfinite(keypoints).all(axis=(-1, -2)) & (mask > 0)
    if bad.any():
        b, t = np.argwhere(bad)[0]
        raise ValueError(
            f"{int(bad.sum())} valid frames have non-finite keypoints (first: sequence {b}, frame {t}); "
            "set mask 0 on missing frames"
        )
    if not (mask > 0).any(axis=1).all():
        empty = np.flatnonzero(~(mask > 0).any(axis=1)).tolist()
        raise ValueError(f"sequences {empty} have no valid frame")


@functools.partial(jax.jit, static_argnames=("init",))
def _prepare(problem: RetargetProblem, keypoints, joint_frames, first, init: str):
    targets = human_targets(problem, keypoints)
    take = lambda x: jnp.take_along_axis(x, first.reshape((-1,) + (1,) * (x.ndim - 1)), axis=1)[:, 0]
    kp0 = take(keypoints)
    jf0 = None if joint_frames is None else take(joint_frames)
    q0 = initial_q(problem, kp0, jf0, init)
    return targets, problem.space.from_q(q0)


def retarget_batch(
    mj_model: mujoco.MjModel,
    keypoints: Any,
    *,
    has_wrist: bool,
    joint_frames: Any | None = None,
    mask: Any | None = None,
    config: RetargetConfig | None = None,
    temporal_weight: Any | None = None,
) -> tuple[jax.Array, SolveInfo]:
    """Retargets a batch of human hand sequences to robot joint trajectories.

    Args:
      mj_model: model containing the robot (``config.robot``'s joints, bodies and sites).
      keypoints: ``[B, T, 21, 3]`` keypoints in metres, OpenPose order, right hand. With
        ``has_wrist`` they are in the world (table) frame; otherwise in any hand-attached frame.
      has_wrist: True if the keypoints carry the world wrist trajectory (the arm follows it);
        False for hand-only tracks (the arm is held at ``config.fixed_arm_qpos``).
      joint_frames: optional ``[B, T, 16, 4, 4]`` MANO-style global joint frames (wrist, then 3
        per finger, thumb..little) for the q0 heuristic.
      mask: optional ``[B, T]``, 1 = valid frame. Invalid frames hold the previous solution.
      config: retargeting config (``default_config()`` if None).
      temporal_weight: optional ``[B, T]`` factor (>= 0) on the temporal weight ``alpha`` per
        frame (default 1 everywhere).

    Returns:
      ``(q [B, T, nq], info)``: joint trajectories in the robot's ``q`` order (Adroit: the 30
      actuated joints) and the per-frame :class:`SolveInfo` ``[B, T]``.

    Raises:
      ValueError: on malformed input (shapes, non-finite valid frames, empty sequences).
    """
    config = default_config() if config is None else config
    kp = np.asarray(keypoints, np.float32)
    m = np.ones(kp.shape[:2], np.float32) if mask is None else np.asarray(mask, np.float32)
    _check_keypoints(kp, m)
    kp = np.where((m > 0)[..., None, None], kp, 0.0)
    # invalid frames copy the nearest earlier valid frame, so targets stay finite and smooth
    if (m <= 0).any():
        kp = kp.copy()
        for b in range(kp.shape[0]):
            valid = np.flatnonzero(m[b] > 0)
            idx = valid[np.clip(np.searchsorted(valid, np.arange(kp.shape[1]), side="right") - 1, 0, None)]
            kp[b] = kp[b, idx]
    jf = None
    if joint_frames is not None:
        jf = np.asarray(joint_frames, np.float32)
        if jf.shape != kp.shape[:2] + (16, 4, 4):
            raise ValueError(f"joint_frames must be [B, T, 16, 4, 4] = {kp.shape[:2] + (16, 4, 4)}, got {jf.shape}")
        jf = np.where((m > 0)[..., None, None, None], np.nan_to_num(jf), np.eye(4, dtype=np.float32))
    tw = None
    if temporal_weight is not None:
        tw = np.asarray(temporal_weight, np.float32)
        if tw.shape != m.shape or not np.isfinite(tw).all() or (tw < 0).any():
            raise ValueError(f"temporal_weight must be finite, >= 0 and [B, T] = {m.shape}, got shape {tw.shape}")
        tw = jnp.asarray(tw)
    problem = build_problem(mj_model, config, use_wrist=has_wrist)
    first = np.argmax(m > 0, axis=1).astype(np.int32)
    targets, z0 = _prepare(problem, jnp.asarray(kp), None if jf is None else jnp.asarray(jf), jnp.asarray(first), config.init)
    z, info = solve_batch(problem, targets, z0, jnp.asarray(m), config.solver, tw)
    return problem.space.to_q(z), info


def retarget_sequence(
    mj_model: mujoco.MjModel,
    keypoints: Any,
    *,
    has_wrist: bool,
    joint_frames: Any | None = None,
    mask: Any | None = None,
    config: RetargetConfig | None = None,
) -> tuple[jax.Array, SolveInfo]:
    """:func:`retarget_batch` for one sequence: ``keypoints [T, 21, 3]`` -> ``(q [T, nq], info [T])``."""
    kp = np.asarray(keypoints)
    if kp.ndim != 3:
        raise ValueError(f"keypoints must be [T, 21, 3], got {kp.shape}")
    jf = None if joint_frames is None else np.asarray(joint_frames)[None]
    mk = None if mask is None else np.asarray(mask)[None]
    q, info = retarget_batch(mj_model, kp[None], has_wrist=has_wrist, joint_frames=jf, mask=mk, config=config)
    return q[0], jax.tree_util.tree_map(lambda x: x[0], info)


@struct.dataclass
class ActionInfo:
    """Report of :func:`estimate_actions`.

    Attributes:
      clipped: ``[B, M, nu]`` actions that were outside [-1, 1] before clipping.
      clip_count: ``[]`` number of clipped valid entries.
      clip_fraction: ``[]`` their fraction of all valid entries.
      ctrl: ``[B, M, nu]`` unclipped controls.
      joint_force: ``[B, M, nu]`` joint forces the actuators must produce.
      mask: ``[B, M]`` valid samples (up to each sequence's last valid frame).
      time: ``[M]`` sample times (s).
    """

    clipped: jax.Array
    clip_count: jax.Array
    clip_fraction: jax.Array
    ctrl: jax.Array
    joint_force: jax.Array
    mask: jax.Array
    time: jax.Array


@functools.partial(jax.jit, static_argnames=("fps", "dt"))
def _resample_batch(q: jax.Array, fps: float, dt: float):
    t, pos, vel, acc = jax.vmap(lambda x: spline.resample(x, fps, dt))(q)
    return t[0], pos, vel, acc


def estimate_actions(
    mj_model: mujoco.MjModel,
    q: Any,
    fps: float,
    *,
    mask: Any | None = None,
    base_qpos: Any | None = None,
    config: RetargetConfig | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, ActionInfo]:
    """Control-rate states and normalised actions that reproduce joint trajectories.

    Each sequence of robot joints at the video rate is fitted with a minimum-jerk spline, sampled
    every ``config.actions.control_dt`` (25 Hz -> 100 Hz: 4 samples per frame), and the actuator
    controls that produce the spline's acceleration are found by inverse dynamics (terms:
    ``config.actions.force_terms``, see :mod:`retarget.actions`).

    Args:
      mj_model: the env model (its robot joints by name; other joints stay at ``base_qpos`` with
        zero velocity and acceleration).
      q: ``[B, T, nq]`` robot joints in the robot's ``q`` order (``retarget_batch`` output).
      fps: video frame rate of ``q`` (Hz).
      mask: optional ``[B, T]`` valid frames; samples after a sequence's last valid frame are
        marked invalid in ``info.mask``, and the spline is fitted with the frames there
        holding the last valid one (invalid frames inside hold the previous value).
      base_qpos: optional ``[nq_model]`` for the non-robot joints (default: the model's qpos0).
      config: config (``default_config()`` if None).

    Returns:
      ``(actions [B, M, nu], qpos [B, M, nq_model], qvel [B, M, nv], qacc [B, M, nv], info)``.
    """
    config = default_config() if config is None else config
    robot = get_robot(config.robot)
    q = jnp.asarray(q, jnp.float32)
    if q.ndim != 3 or q.shape[-1] != len(robot.joints):
        raise ValueError(f"q must be [B, T, {len(robot.joints)}], got {q.shape}")
    B, T, _ = q.shape
    if T < 2:
        raise ValueError("need at least 2 frames per sequence")
    m = np.ones((B, T), np.float32) if mask is None else np.asarray(mask, np.float32)
    if m.shape != (B, T):
        raise ValueError(f"mask must be [B, T] = {(B, T)}, got {m.shape}")
    last_frame = T - 1 - np.argmax(m[:, ::-1] > 0, axis=1)
    # the padding after a sequence's end (whatever the batch's longest one needed) would enter
    # the global fit as a step, and the spline rings before a step, inside the valid samples
    # (large clamp, 20 demos: a finger swung 0.1 rad between constant frames and pushed 6 mm
    # into the object in the last valid samples, against a padding that opened the hand)
    pad = (np.arange(T)[None, :] > last_frame[:, None])[..., None]
    q = jnp.where(pad, q[np.arange(B), last_frame][:, None], q)
    dt = float(config.actions.control_dt)
    t, pos, vel, acc = _resample_batch(q, float(fps), dt)
    M = t.shape[0]
    jid = joint_ids(mj_model, robot.joints)
    qadr = np.asarray([mj_model.jnt_qposadr[j] for j in jid])
    dadr = np.asarray([mj_model.jnt_dofadr[j] for j in jid])
    base = np.asarray(mj_model.qpos0 if base_qpos is None else base_qpos, np.float32)
    if base.shape != (mj_model.nq,):
        raise ValueError(f"base_qpos must be [{mj_model.nq}], got {base.shape}")
    qpos = jnp.broadcast_to(jnp.asarray(base), (B, M, mj_model.nq)).at[..., qadr].set(pos)
    qvel = jnp.zeros((B, M, mj_model.nv), jnp.float32).at[..., dadr].set(vel)
    qacc = jnp.zeros((B, M, mj_model.nv), jnp.float32).at[..., dadr].set(acc)
    mx = act.inverse_dynamics_model(mj_model)
    amap = act.actuator_map(mj_model)
    flat = lambda x: x.reshape((B * M,) + x.shape[2:])
    qfrc = act.joint_forces(mx, flat(qpos), flat(qvel), flat(qacc), config.actions.force_terms)
    ctrl = act.forces_to_ctrl(amap, qfrc, flat(qpos), flat(qvel)).reshape(B, M, -1)
    actions, clipped = act.normalize(amap, ctrl)
    last = last_frame.astype(np.float32) / fps
    valid = jnp.asarray(np.asarray(t)[None, :] <= last[:, None] + 1e-6)
    clipped = clipped & valid[..., None]
    count = jnp.sum(clipped)
    info = ActionInfo(
        clipped=clipped,
        clip_count=count,
        clip_fraction=count / jnp.maximum(jnp.sum(valid) * ctrl.shape[-1], 1),
        ctrl=ctrl,
        joint_force=qfrc[:, np.asarray(amap.dof_index)].reshape(B, M, -1),
        mask=valid,
        time=t,
    )
    return actions, qpos, qvel, qacc, info
