"""Robot actions from a joint trajectory: MJX inverse dynamics and actuator inversion.

Which force terms the actuators must produce (``ActionConfig.force_terms``):

* ``rigid_body`` (default): ``tau = M(q) qacc + c(q, qvel) - qfrc_passive`` -- inertia, gravity,
  Coriolis/centrifugal and the passive joint damping/springs, without the constraint forces
  (contacts, joint and tendon limits, friction loss). It is MuJoCo's ``qfrc_inverse +
  qfrc_constraint``, computed here by ``mjx.inverse`` on the model with contacts and constraints
  disabled, which also skips collision detection. Keeping gravity matters for Adroit: the arm's
  position servo (gain 500, bias -200) sags ~0.24 m under the hand's weight otherwise.
  Constraint forces are dropped because the retargeted motion should not rely on them, and
  because MJX and MuJoCo C resolve them differently (``stack_and_assets.md`` section 8).
* ``dexmv``: ``tau = M(q) qacc - qfrc_passive`` (DexMV ``compute_actuator_input``:
  ``qfrc_inverse - qfrc_bias + qfrc_constraint``), also dropping gravity and Coriolis.

The affine position actuators (``force = gain * ctrl + b0 + b1 * length + b2 * velocity``, joint
transmission with gear g: ``length = g * q``, joint force ``= g * force``) are inverted exactly,
``ctrl = (tau / g - b0 - b1 * g q - b2 * g qvel) / gain``; gains, biases and ctrl ranges are read
from the model. Actions are the env's normalised controls, ``a = (ctrl - mid) / half_range``
clipped to [-1, 1]; clipped entries are counted.
"""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx


@struct.dataclass
class ActuatorMap:
    """Affine joint actuators of the robot, in actuator order (``[nu]`` arrays).

    Attributes:
      gain: ``gainprm[0]``.
      bias: ``[nu, 3]`` ``biasprm[0:3]`` (constant, length, velocity).
      gear: transmission gear.
      ctrl_mid, ctrl_half: middle and half width of each ctrlrange.
      qpos_index / dof_index: static qpos / dof address of each actuator's joint.
    """

    gain: jax.Array
    bias: jax.Array
    gear: jax.Array
    ctrl_mid: jax.Array
    ctrl_half: jax.Array
    qpos_index: tuple[int, ...] = struct.field(pytree_node=False)
    dof_index: tuple[int, ...] = struct.field(pytree_node=False)


def actuator_map(mj_model: mujoco.MjModel) -> ActuatorMap:
    """Reads the actuators of ``mj_model``.

    Raises:
      ValueError: an actuator is not a fixed-gain, affine/no-bias, activation-free actuator on a
        hinge/slide joint with a ctrlrange (the only kind that can be inverted exactly here).
    """
    m = mj_model
    qadr, dadr = [], []
    for a in range(m.nu):
        name = m.actuator(a).name
        problems = []
        if int(m.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            problems.append("transmission is not a joint")
        if int(m.actuator_dyntype[a]) != int(mujoco.mjtDyn.mjDYN_NONE):
            problems.append("has activation dynamics")
        if int(m.actuator_gaintype[a]) != int(mujoco.mjtGain.mjGAIN_FIXED):
            problems.append("gain is not fixed")
        if int(m.actuator_biastype[a]) not in (int(mujoco.mjtBias.mjBIAS_NONE), int(mujoco.mjtBias.mjBIAS_AFFINE)):
            problems.append("bias is not affine")
        if not m.actuator_ctrllimited[a]:
            problems.append("has no ctrlrange")
        j = int(m.actuator_trnid[a, 0])
        if j >= 0 and int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            problems.append("joint is not a hinge or slide")
        if problems:
            raise ValueError(f"actuator {name!r} cannot be inverted: {', '.join(problems)}")
        qadr.append(int(m.jnt_qposadr[j]))
        dadr.append(int(m.jnt_dofadr[j]))
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    bias = np.where((m.actuator_biastype == int(mujoco.mjtBias.mjBIAS_AFFINE))[:, None], m.actuator_biasprm[:, :3], 0.0)
    f32 = lambda x: jnp.asarray(np.asarray(x), jnp.float32)
    return ActuatorMap(
        gain=f32(m.actuator_gainprm[:, 0]),
        bias=f32(bias),
        gear=f32(m.actuator_gear[:, 0]),
        ctrl_mid=f32(0.5 * (lo + hi)),
        ctrl_half=f32(0.5 * (hi - lo)),
        qpos_index=tuple(qadr),
        dof_index=tuple(dadr),
    )


def forces_to_ctrl(amap: ActuatorMap, qfrc: jax.Array, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """Controls ``[..., nu]`` whose actuator forces equal the joint forces ``qfrc`` ``[..., nv]``."""
    q = qpos[..., np.asarray(amap.qpos_index)]
    qd = qvel[..., np.asarray(amap.dof_index)]
    tau = qfrc[..., np.asarray(amap.dof_index)]
    force = tau / amap.gear
    return (force - amap.bias[:, 0] - amap.bias[:, 1] * amap.gear * q - amap.bias[:, 2] * amap.gear * qd) / amap.gain


def ctrl_to_force(amap: ActuatorMap, ctrl: jax.Array, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """Actuator joint forces ``[..., nu]`` of controls ``ctrl`` (the forward map, for checks)."""
    q = qpos[..., np.asarray(amap.qpos_index)]
    qd = qvel[..., np.asarray(amap.dof_index)]
    force = amap.gain * ctrl + amap.bias[:, 0] + amap.bias[:, 1] * amap.gear * q + amap.bias[:, 2] * amap.gear * qd
    return amap.gear * force


def normalize(amap: ActuatorMap, ctrl: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Env actions of controls: ``(clip((ctrl - mid) / half, -1, 1), clipped [..., nu] bool)``."""
    a = (ctrl - amap.ctrl_mid) / amap.ctrl_half
    return jnp.clip(a, -1.0, 1.0), jnp.abs(a) > 1.0


def denormalize(amap: ActuatorMap, action: jax.Array) -> jax.Array:
    """Controls of env actions (``mid + a * half``, a clipped to [-1, 1])."""
    return amap.ctrl_mid + jnp.clip(action, -1.0, 1.0) * amap.ctrl_half


def inverse_dynamics_model(mj_model: mujoco.MjModel) -> mjx.Model:
    """MJX model for the ``rigid_body`` / ``dexmv`` terms: contacts and constraints disabled.

    The caller's model is not modified.
    """
    m = copy.deepcopy(mj_model)
    m.opt.noslip_iterations = 0  # MJX has no noslip solver (irrelevant without constraints)
    off = mujoco.mjtDisableBit
    # sensors off too: touch sensors need contacts, and actions need no sensor data
    m.opt.disableflags |= int(off.mjDSBL_CONTACT) | int(off.mjDSBL_CONSTRAINT) | int(off.mjDSBL_SENSOR)
    # sensors are off here, but MJX refuses to load some kinds at all (e.g. contact sensors
    # matching bodies, as the relocate env's touch sensing uses): make them all clocks
    m.sensor_type[:] = int(mujoco.mjtSensor.mjSENS_CLOCK)
    return mjx.put_model(m)


def _inverse_one(mx: mjx.Model, qpos: jax.Array, qvel: jax.Array, qacc: jax.Array) -> tuple[jax.Array, jax.Array]:
    d = mjx.make_data(mx).replace(qpos=qpos, qvel=qvel, qacc=qacc)
    d = mjx.inverse(mx, d)
    return d.qfrc_inverse, d.qfrc_bias


@jax.jit
def inverse_dynamics(mx: mjx.Model, qpos: jax.Array, qvel: jax.Array, qacc: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``mjx.inverse`` over a batch of states.

    Args:
      mx: model from :func:`inverse_dynamics_model`.
      qpos: ``[K, nq]``; qvel, qacc: ``[K, nv]``.

    Returns:
      ``(qfrc_inverse [K, nv], qfrc_bias [K, nv])``; with constraints disabled qfrc_inverse is
      ``M qacc + qfrc_bias - qfrc_passive``.
    """
    fn = lambda x: _inverse_one(mx, *x)
    return jax.lax.map(fn, (qpos, qvel, qacc), batch_size=min(_CHUNK, qpos.shape[0]))


_CHUNK = 512  # states per vmapped mjx.inverse call; inputs are padded to a multiple of it


def joint_forces(
    mx: mjx.Model, qpos: jax.Array, qvel: jax.Array, qacc: jax.Array, force_terms: str
) -> jax.Array:
    """Joint forces ``[K, nv]`` the actuators must produce (``force_terms``: module docstring)."""
    if force_terms not in ("rigid_body", "dexmv"):
        raise ValueError(f"unknown force_terms {force_terms!r}; valid: ['rigid_body', 'dexmv']")
    k = qpos.shape[0]
    pad = -k % _CHUNK  # one compiled program per multiple of the chunk size, not per length
    padded = [jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad,) + x.shape[1:])]) for x in (qpos, qvel, qacc)]
    qfrc_inverse, qfrc_bias = inverse_dynamics(mx, *padded)
    qfrc_inverse, qfrc_bias = qfrc_inverse[:k], qfrc_bias[:k]
    return qfrc_inverse if force_terms == "rigid_body" else qfrc_inverse - qfrc_bias
