"""Initial joint guesses (q0) for the first frame of a sequence.

Two heuristics, both ending in the tendon-coupled joint space inside the limits:

* :func:`mano_q0` (when MANO-style global joint frames are given): each robot finger joint takes
  the twist of the human joint's parent-relative rotation about a fixed axis, DexMV's "chain
  matching" (``get_robot_joint_pos_from_hand_frame``), with the twist in closed form instead of
  DexMV's 360-angle grid search.
* :func:`keypoint_q0` (keypoints only): each robot finger joint takes the signed angle between
  the two human bones around it, measured about that joint's axis, with both sides expressed in
  their hand frames (:func:`retarget.kinematics.hand_frame`).

With a wrist trajectory the arm starts from a linearised palm-pose match: the slide joints move
the palm origin onto the human wrist and the hinge joints rotate it by the rotation vector
between the reference and target palm orientations (the slide axes are read from the model:
for Adroit ARTx moves along -x, ARTy along +z, ARTz along +y of the world, DexMV's
``joint2world``). The first frame then gets ``solver.first_frame_iters`` iterations.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from retarget.kinematics import forward_kinematics, hand_frame, point_jacobians
from retarget.problem import RetargetProblem, human_targets, to_world
from retarget.robots import HUMAN_PALM_FRAME

# parent of each of the 16 MANO joint frames (wrist, then thumb, index, middle, ring, little x3)
MANO_PARENTS = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)


def _rotation_log(R: jax.Array) -> jax.Array:
    """Rotation vector of ``[..., 3, 3]`` rotations (accurate away from pi)."""
    s = jnp.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    cos = jnp.clip((jnp.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = jnp.arccos(cos)
    sin = jnp.sin(angle)
    scale = jnp.where(sin > 1e-6, angle / (2.0 * jnp.maximum(sin, 1e-6)), 0.5)
    return s * scale[..., None]


def _twist(R: jax.Array, axis: jax.Array) -> jax.Array:
    """Twist angle of rotations ``[..., 3, 3]`` about unit ``axis`` ``[3]``, in (-pi, pi].

    With the quaternion (w, v) of R, the twist is 2 atan2(v.a, w); since v / w equals the skew
    part of R over 1 + trace(R), this is 2 atan2(skew(R).a, 1 + trace(R)).
    """
    s = jnp.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    tr = jnp.trace(R, axis1=-2, axis2=-1)
    angle = 2.0 * jnp.arctan2(s @ axis, 1.0 + tr)
    return jnp.where(angle > jnp.pi, angle - 2 * jnp.pi, angle)


def _hand_joint_index(problem: RetargetProblem, name: str) -> int:
    return problem.robot.joints.index(name)


def _reference_axes(problem: RetargetProblem) -> jax.Array:
    """World axes ``[nq, 3]`` of the robot joints at the reference pose."""
    fk = forward_kinematics(problem.tree, problem.space.to_q(problem.z_ref))
    axes = jnp.zeros((problem.tree.nq, 3))
    return axes.at[np.asarray(problem.tree.joint_q)].set(fk.xaxis)


def arm_q0(problem: RetargetProblem, keypoints: jax.Array) -> jax.Array:
    """Arm joints ``[..., n_arm]`` that bring the reference palm pose onto the human wrist pose.

    Hand-only problems return the fixed arm pose.
    """
    n_arm = len(problem.robot.arm_joints)
    space = problem.space
    q_ref = space.to_q(problem.z_ref)
    if not problem.use_wrist:
        return jnp.broadcast_to(q_ref[:n_arm], keypoints.shape[:-2] + (n_arm,))
    fk = forward_kinematics(problem.tree, q_ref)
    J = point_jacobians(problem.tree, fk)[problem.palm_point][:, :n_arm]  # [3, n_arm]
    tree_types = np.zeros(problem.tree.nq, int)
    tree_types[np.asarray(problem.tree.joint_q)] = np.asarray(problem.tree.joint_types)
    hinge = jnp.asarray(tree_types[:n_arm] == int(mujoco.mjtJoint.mjJNT_HINGE))
    axes = _reference_axes(problem)[:n_arm]  # [n_arm, 3]
    targets = human_targets(problem, keypoints)
    dp = targets.wrist_pos - fk.points[problem.palm_point]
    slide_J = jnp.where(hinge[None, :], 0.0, J)
    t = dp @ jnp.linalg.pinv(slide_J).T
    R_ref = fk.xmat[problem.palm_body]
    omega = _rotation_log(jnp.einsum("...ij,kj->...ik", targets.wrist_rot, R_ref))  # R* R_ref^T
    rot_A = jnp.where(hinge[:, None], axes, 0.0).T  # [3, n_arm]
    theta = omega @ jnp.linalg.pinv(rot_A).T
    return q_ref[:n_arm] + jnp.where(hinge, theta, t)


def keypoint_q0(problem: RetargetProblem, keypoints: jax.Array) -> jax.Array:
    """q0 ``[..., nq]`` from human keypoints ``[..., 21, 3]`` (projected into the limits)."""
    kp = to_world(problem, keypoints)
    frame = hand_frame(kp[..., np.asarray(HUMAN_PALM_FRAME), :])
    local_axes = _reference_axes(problem) @ problem.ref_frame  # robot joint axes in the robot hand frame
    q = jnp.zeros(keypoints.shape[:-2] + (problem.tree.nq,))
    for name, (a, b, c) in problem.robot.keypoint_chains:
        j = _hand_joint_index(problem, name)
        axis = local_axes[j] / jnp.linalg.norm(local_axes[j])
        b1 = jnp.einsum("...i,...ij->...j", kp[..., b, :] - kp[..., a, :], frame)
        b2 = jnp.einsum("...i,...ij->...j", kp[..., c, :] - kp[..., b, :], frame)
        u1 = b1 - (b1 @ axis)[..., None] * axis
        u2 = b2 - (b2 @ axis)[..., None] * axis
        angle = jnp.arctan2(jnp.cross(u1, u2) @ axis, jnp.sum(u1 * u2, -1))
        q = q.at[..., j].set(angle)
    q = q.at[..., : len(problem.robot.arm_joints)].set(arm_q0(problem, keypoints))
    return problem.space.project(q)


def mano_q0(problem: RetargetProblem, keypoints: jax.Array, joint_frames: jax.Array) -> jax.Array:
    """q0 ``[..., nq]`` from MANO-style global joint frames ``[..., 16, 4, 4]``.

    Finger joints come from the frames (DexMV's table in ``robots.py``); joints the table does
    not cover come from :func:`keypoint_q0`; the arm from :func:`arm_q0`.
    """
    q = keypoint_q0(problem, keypoints)
    R = joint_frames[..., :3, :3]
    for name, (frame, axis) in problem.robot.mano_projection:
        parent = MANO_PARENTS[frame]
        rel = jnp.einsum("...ji,...jk->...ik", R[..., parent, :, :], R[..., frame, :, :])
        ax = jnp.asarray(axis) / np.linalg.norm(axis)
        q = q.at[..., _hand_joint_index(problem, name)].set(_twist(rel, ax))
    return problem.space.project(q)


def initial_q(problem: RetargetProblem, keypoints: jax.Array, joint_frames: jax.Array | None, method: str) -> jax.Array:
    """q0 ``[..., nq]`` by ``method`` (``heuristic`` or ``zero``); see the module docstring."""
    if method == "zero":
        q = jnp.zeros(keypoints.shape[:-2] + (problem.tree.nq,))
        q = q.at[..., : len(problem.robot.arm_joints)].set(arm_q0(problem, keypoints))
        return problem.space.project(q)
    if method != "heuristic":
        raise ValueError(f"unknown init {method!r}; valid: ['heuristic', 'zero']")
    if joint_frames is not None:
        return mano_q0(problem, keypoints, joint_frames)
    return keypoint_q0(problem, keypoints)
