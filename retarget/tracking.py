"""Feedback-corrected actions: the inverse-dynamics actions replayed under a PI tracking loop.

Inverse dynamics gives the controls of the demo's motion in free space; it cannot know the
contact forces of the grasp, the load of a held object on each joint, or the drift of an
open-loop replay. Here the env itself replays the demo from its first state with the
inverse-dynamics actions as feed-forward and a PI correction on the joint-position error,

    ctrl_t = ctrl_ff_t + kp * e_t + ki * sum_{s<=t} e_s * dt,   e_t = q_ref_{t+1} - q_t,

and the controls it applied are recorded as the demo's actions. The simulator is
deterministic, so replaying the recorded actions open loop from the same first state
reproduces the tracked trajectory exactly: the actions carry their own correction. The
gains are in control units per unit of joint error (the actuators are position servos, so a
control offset of e moves the joint's set point by e).

All of it is one jitted, vmapped ``lax.scan`` over the env's ``step``: on the native backend it
runs at the engine's speed.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

N_ARM = 8  # ARTx..ARRz and WRJ1, WRJ0: the joints that carry the hand (the rest are fingers)


@dataclasses.dataclass(frozen=True)
class TrackConfig:
    """PI tracking of the demo's joint trajectory (see the module docstring).

    Attributes:
      enabled: apply the correction (False: the inverse-dynamics actions as they are).
      arm_kp, arm_ki: gains of the 6 arm and 2 wrist joints (per unit error; ki per second).
      hand_kp, hand_ki: gains of the 22 finger joints.
      integral_limit: bound of each joint's integral term (control units): keeps a joint
        that cannot follow (a finger stopped by the object) from winding up.
    """

    enabled: bool = True
    arm_kp: float = 2.0
    arm_ki: float = 5.0
    hand_kp: float = 4.0
    hand_ki: float = 10.0
    integral_limit: float = 1.0

    def __post_init__(self):
        if min(self.arm_kp, self.arm_ki, self.hand_kp, self.hand_ki, self.integral_limit) < 0:
            raise ValueError(f"tracking gains and integral_limit must be >= 0, got {self}")


OPEN_LOOP = TrackConfig(enabled=False, arm_kp=0.0, arm_ki=0.0, hand_kp=0.0, hand_ki=0.0)  # zero gains: a plain replay


def _gains(cfg: TrackConfig, nu: int) -> tuple[np.ndarray, np.ndarray]:
    kp = np.r_[np.full(N_ARM, cfg.arm_kp), np.full(nu - N_ARM, cfg.hand_kp)].astype(np.float32)
    ki = np.r_[np.full(N_ARM, cfg.arm_ki), np.full(nu - N_ARM, cfg.hand_ki)].astype(np.float32)
    return kp, ki


def track_actions(env, qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray, mask: np.ndarray,
                  mocap_pos: np.ndarray, cfg: TrackConfig = TrackConfig(), *,
                  dt: float = 0.01) -> tuple[np.ndarray, np.ndarray, dict]:
    """Replays the demos under PI tracking and returns the actions it applied.

    Args:
      env: the task env (its ``reset_to`` and ``step``; position actuators on the first
        ``env.action_size`` joints, in qpos order).
      qpos: ``[N, H, nq]`` demo states (the reference: ``qpos[:, t + 1]`` is the goal of action t).
      qvel: ``[N, H, nv]`` demo velocities (only ``qvel[:, 0]`` is used: the replay's start).
      actions: ``[N, H, nu]`` feed-forward actions in [-1, 1].
      mask: ``[N, H]`` valid steps; the error is not integrated on padding.
      mocap_pos: ``[N, nmocap, 3]`` the episode's mocap bodies (relocate: the target).
      cfg: gains.
      dt: control period (s) of the integral term (DexMV's 100 Hz control).

    Returns:
      ``(actions [N, H, nu], sim_qpos [N, H, nq], info)``: the applied actions (in [-1, 1]),
      the states after each of them, and ``info`` with the fraction of valid action entries at
      the bounds (``clipped_action_fraction``) and the velocities after each action
      (``qvel [N, H, nv]``).
    """
    nu = env.action_size
    N, H = actions.shape[:2]
    for name, x, want in (("qpos", qpos, (N, H)), ("qvel", qvel, (N, H)), ("mask", mask, (N, H))):
        if x.shape[:2] != want:
            raise ValueError(f"{name} has shape {x.shape}; expected leading dims {want} like actions")
    if actions.shape[-1] != nu:
        raise ValueError(f"actions have {actions.shape[-1]} entries per step; the env has {nu} actuators")
    m = env.mj_model
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    half = jnp.asarray(0.5 * (hi - lo), jnp.float32)
    kp, ki = (jnp.asarray(g) for g in _gains(cfg, nu))
    ref_next = np.concatenate([qpos[:, 1:, :nu], qpos[:, -1:, :nu]], 1)
    step_mask = np.concatenate([mask[:, 1:], np.zeros_like(mask[:, :1])], 1)
    sim_q, sim_v, applied = _tracked_replay(env)(
        jnp.asarray(qpos[:, 0]), jnp.asarray(qvel[:, 0]), jnp.asarray(mocap_pos), jnp.asarray(actions),
        jnp.asarray(ref_next), jnp.asarray(step_mask), kp, ki, half, jnp.float32(dt),
        jnp.float32(cfg.integral_limit))
    applied = np.asarray(applied)
    valid = mask > 0
    at_bound = (np.abs(applied) >= 1.0 - 1e-6) & valid[..., None]
    info = {"clipped_action_fraction": float(at_bound.sum() / max(valid.sum() * nu, 1)),
            "qvel": np.asarray(sim_v)}
    return applied, np.asarray(sim_q), info


def replay(env, qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray, mask: np.ndarray,
           mocap_pos: np.ndarray) -> np.ndarray:
    """Open-loop replay of ``actions [N, H, nu]`` from each demo's first state (no correction).

    Returns:
      ``[N, H, nq]``: the state after each action (the same program as :func:`track_actions`,
      with zero gains).
    """
    return track_actions(env, qpos, qvel, actions, mask, mocap_pos, OPEN_LOOP)[1]


@functools.lru_cache(maxsize=8)
def _tracked_replay(env):
    """The env's jitted, vmapped tracked replay (one per env, so the gains do not recompile it)."""

    def one(q0, v0, mocap, actions, ref_next, step_mask, kp, ki, half, dt, ilim):
        state = env.reset_to(jax.random.PRNGKey(0), q0, v0, mocap)

        def body(carry, x):
            state, integ = carry
            ff, ref, valid = x
            err = (ref - state.physics.qpos[:nu]) * valid
            integ = jnp.clip(integ + ki * err * dt, -ilim, ilim)
            act = jnp.clip(ff + (kp * err + integ) / half, -1.0, 1.0)
            state = env.step(state, act)
            return (state, integ), (state.physics.qpos, state.physics.qvel, act)

        nu = kp.shape[0]
        _, out = jax.lax.scan(body, (state, jnp.zeros(nu)), (actions, ref_next, step_mask))
        return out

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, 0, 0, None, None, None, None, None)))
