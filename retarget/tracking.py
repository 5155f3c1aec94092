"""Feedback-corrected actions: the inverse-dynamics actions replayed under a PI tracking loop
(with a velocity term on the arm's slides and the wrist).

Inverse dynamics gives the controls of the demo's motion in free space; it cannot know the
contact forces of the grasp, the load of a held object on each joint, or the drift of an
open-loop replay. Here the env itself replays the demo from its first state with the
inverse-dynamics actions as feed-forward and a PI correction on the joint-position error (with
a velocity term on the arm's slides and the wrist, below),

    ctrl_t = ctrl_ff_t + kp * e_t + kd * (v_ref_{t+1} - v_t) + ki * sum_{s<=t} e_s * dt,
    e_t = q_ref_{t+1} - q_t,

and the controls it applied are recorded as the demo's actions. The simulator is
deterministic, so replaying the recorded actions open loop from the same first state
reproduces the tracked trajectory exactly: the actions carry their own correction. The
gains are in control units per unit of joint error (the actuators are position servos, so a
control offset of e moves the joint's set point by e).

The velocity term damps the arm's slides and the wrist (``arm_damping_ratio``). The P term
stiffens their servos without damping them: the slides carry the whole 4.9 kg hand on 200 N/m
springs with 20 N s/m of joint damping, which ``arm_kp`` 2 makes 1,200 N/m at a damping ratio
of 0.13, and the wrist's flexion (WRJ0) is at 0.06. Undamped, the slides ring at about 2.5 Hz
and swing the palm by 1-3 cm about its path as the hand reaches the object, where the palm
meets a standing bottle before the fingers close (``benchmarks/bench_replay``). Each joint's
gain is sized from its stiffness under the loop, ``k = gain * kp - bias``, and its inertia
``M`` (the mass matrix's diagonal at the model's ``qpos0``) to bring its damping ratio up to
the target, ``kd = (2 zeta sqrt(k M) - damping) / gain``; the control is held for a control
period ``T``, over which a velocity feedback is stable only while ``kd gain T < M``, so the
added damping is capped at ``M / (2 T)`` (the wrist's 0.006 kg m^2 flexion reaches a damping
ratio of about 0.4 under the cap, the slides the full target). The arm's rotations get none: ARRz is damped enough already,
and ARRx and ARRy are coupled to the slides (their inertia with the slides free is 0.024
kg m^2, not the diagonal's 0.55), so a gain sized on their own inertia made the replay
unstable (20 bottle demos: arm error 3.6 -> 86 mm).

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
      arm_damping_ratio: damping ratio the velocity term brings the arm's slides and the wrist
        up to (the module docstring; 0: no velocity term). It halves the replays' arm error
        (100 demos per object: 0.72-0.77 -> 0.36-0.44 cm).
      hand_kp, hand_ki: gains of the 22 finger joints. The loop holds a finger to its
        reference, so it also pulls back the grip torques the translation adds to the
        feed-forward (``grasp.grip_force``): 2 and 5 against 4 and 10 (with the velocity
        term, 100 demos per object) raise the replay lift from 34-70 % to 50-77 % and the
        replay success of the bottle 15 -> 22 %, the box 16 -> 25 %, the mug 53 -> 61 %, the
        can 32 -> 46 %; the finger RMSE rises to 0.043-0.046 rad (the clamp 0.054 -> 0.059:
        it is gripped in more replays, and in some tilted off its reference pose). Inverse
        dynamics alone (``enabled=False``) lifts more still, 53-87 %, with the fingers
        0.14-0.20 rad off their reference (BENCHMARKS.md, "validation gates").
      integral_limit: bound of each joint's integral term (control units): keeps a joint
        that cannot follow (a finger stopped by the object) from winding up.
      retries: more gain sets, each ``(arm_damping_ratio, hand_kp, hand_ki)`` (the other
        settings as above), that every demo is tracked with as well: a replay in contact is
        chaotic, and which gains track a given demo best varies from demo to demo (a finger
        that pushes the resting object before the grasp leaves it elsewhere in the hand).
        ``experiments.translate`` keeps, per demo, the set whose replay tracks the fingers
        best among those whose replay lifts and succeeds wherever the first set's does
        (:func:`gain_sets`; ``()``: the first set alone). Each set costs one more tracked
        replay. With the two defaults (100 demos per object, finger RMSE / lift / success):
        the clamp 0.059 / 55 % / 19 % -> 0.047 / 62 % / 25 %, the mug 0.046 / 76 % / 61 % ->
        0.039 / 80 % / 67 % (BENCHMARKS.md, "validation gates").
      retry_above: a demo is tracked with the ``retries`` only where the first set's replay
        has a finger RMSE above this (rad; 0: every demo). 0.04 retries 30-53 % of the
        relocate demos, making a 100-demo mug translation 1.25x faster, with the finger RMSE
        0.002-0.004 rad higher (BENCHMARKS.md, "validation gates").
    """

    enabled: bool = True
    arm_kp: float = 2.0
    arm_ki: float = 5.0
    arm_damping_ratio: float = 0.9
    hand_kp: float = 2.0
    hand_ki: float = 5.0
    integral_limit: float = 1.0
    retries: tuple[tuple[float, float, float], ...] = ((0.9, 4.0, 10.0), (0.0, 4.0, 10.0))
    retry_above: float = 0.0

    def __post_init__(self):
        if min(self.arm_kp, self.arm_ki, self.arm_damping_ratio, self.hand_kp, self.hand_ki, self.integral_limit,
               self.retry_above) < 0:
            raise ValueError(f"tracking gains, integral_limit and retry_above must be >= 0, got {self}")
        for r in self.retries:
            if len(r) != 3 or min(r) < 0:
                raise ValueError(f"each of track.retries is (arm_damping_ratio, hand_kp, hand_ki), all >= 0; "
                                 f"got {r!r} in {self.retries!r}")


def gain_sets(cfg: TrackConfig) -> list[TrackConfig]:
    """The gain sets a demo is tracked with: ``cfg`` itself, then one per ``cfg.retries``
    (``[]`` where the tracking is off)."""
    if not cfg.enabled:
        return []
    return [cfg] + [dataclasses.replace(cfg, arm_damping_ratio=z, hand_kp=p, hand_ki=i, retries=())
                    for z, p, i in cfg.retries]


OPEN_LOOP = TrackConfig(enabled=False, arm_kp=0.0, arm_ki=0.0, arm_damping_ratio=0.0, hand_kp=0.0, hand_ki=0.0,
                        retries=())  # zero gains: a plain replay


def _gains(cfg: TrackConfig, m, nu: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(kp, ki, kd)``, each ``[nu]``: the gains of the first ``nu`` actuators (in joint
    order); ``kd`` in control units per unit of joint velocity (the module docstring), for a
    control period ``dt`` (s)."""
    import mujoco

    kp = np.r_[np.full(N_ARM, cfg.arm_kp), np.full(nu - N_ARM, cfg.hand_kp)].astype(np.float32)
    ki = np.r_[np.full(N_ARM, cfg.arm_ki), np.full(nu - N_ARM, cfg.hand_ki)].astype(np.float32)
    kd = np.zeros(nu, np.float32)
    if cfg.arm_damping_ratio > 0:
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)  # at qpos0
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        # the slides and the wrist (the module docstring: the rotations are left undamped)
        arm = np.array([j for j in range(N_ARM) if m.jnt_type[m.actuator_trnid[j, 0]] == mujoco.mjtJoint.mjJNT_SLIDE
                        or j >= N_ARM - 2])
        # joint torque = gear * (gain * ctrl + bias * gear * q) for these affine position servos
        gear = m.actuator_gear[arm, 0]
        gain, bias = gear * m.actuator_gainprm[arm, 0], gear ** 2 * m.actuator_biasprm[arm, 1]
        dof = m.jnt_dofadr[m.actuator_trnid[arm, 0]]
        inertia, damping = np.diag(M)[dof], m.dof_damping[dof]
        stiffness = gain * kp[arm] - bias
        wanted = 2.0 * cfg.arm_damping_ratio * np.sqrt(stiffness * inertia) - damping
        kd[arm] = np.clip(wanted, 0.0, inertia / (2.0 * dt)) / gain
    return kp, ki, kd


def track_actions(env, qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray, mask: np.ndarray,
                  mocap_pos: np.ndarray, cfg: TrackConfig = TrackConfig(), *,
                  dt: float = 0.01) -> tuple[np.ndarray, np.ndarray, dict]:
    """Replays the demos under PI tracking and returns the actions it applied.

    Args:
      env: the task env (its ``reset_to`` and ``step``; position actuators on the first
        ``env.action_size`` joints, in qpos order).
      qpos: ``[N, H, nq]`` demo states (the reference: ``qpos[:, t + 1]`` is the goal of action t).
      qvel: ``[N, H, nv]`` demo velocities: ``qvel[:, 0]`` starts the replay, and the actuated
        joints' ``qvel[:, t + 1]`` is the velocity term's goal of action t.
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
    kp, ki, kd = (jnp.asarray(g) for g in _gains(cfg, m, nu, dt))
    ref_next = np.concatenate([qpos[:, 1:, :nu], qpos[:, -1:, :nu]], 1)
    # the actuated joints are hinges and slides in qpos order: their dofs are the first nu too
    vel_next = np.concatenate([qvel[:, 1:, :nu], np.zeros_like(qvel[:, -1:, :nu])], 1)
    step_mask = np.concatenate([mask[:, 1:], np.zeros_like(mask[:, :1])], 1)
    sim_q, sim_v, applied = _tracked_replay(env)(
        jnp.asarray(qpos[:, 0]), jnp.asarray(qvel[:, 0]), jnp.asarray(mocap_pos), jnp.asarray(actions),
        jnp.asarray(ref_next), jnp.asarray(vel_next), jnp.asarray(step_mask), kp, ki, kd, half, jnp.float32(dt),
        jnp.float32(cfg.integral_limit))
    applied = np.asarray(applied)
    info = {"clipped_action_fraction": clipped_fraction(applied, mask), "qvel": np.asarray(sim_v)}
    return applied, np.asarray(sim_q), info


def clipped_fraction(actions: np.ndarray, mask: np.ndarray) -> float:
    """Fraction of the valid entries of ``actions [N, H, nu]`` (``mask [N, H]``) at the bounds."""
    valid = mask > 0
    at_bound = (np.abs(actions) >= 1.0 - 1e-6) & valid[..., None]
    return float(at_bound.sum() / max(valid.sum() * actions.shape[-1], 1))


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

    def one(q0, v0, mocap, actions, ref_next, vel_next, step_mask, kp, ki, kd, half, dt, ilim):
        state = env.reset_to(jax.random.PRNGKey(0), q0, v0, mocap)

        def body(carry, x):
            state, integ = carry
            ff, ref, vel, valid = x
            err = (ref - state.physics.qpos[:nu]) * valid
            verr = (vel - state.physics.qvel[:nu]) * valid
            integ = jnp.clip(integ + ki * err * dt, -ilim, ilim)
            act = jnp.clip(ff + (kp * err + kd * verr + integ) / half, -1.0, 1.0)
            state = env.step(state, act)
            return (state, integ), (state.physics.qpos, state.physics.qvel, act)

        nu = kp.shape[0]
        _, out = jax.lax.scan(body, (state, jnp.zeros(nu)), (actions, ref_next, vel_next, step_mask))
        return out

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, 0, 0, 0, None, None, None, None, None, None)))
