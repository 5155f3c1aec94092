"""The retargeting problem of one robot: kinematics, joint space, weights and human targets.

:func:`build_problem` reads everything from an ``mujoco.MjModel`` and a :class:`RetargetConfig`
once; :func:`human_targets` turns human keypoints into per-frame solver targets.

Frames. With a wrist trajectory (``use_wrist=True``) the keypoints are in the world (table)
frame: the TSV targets are the scaled human vectors in world coordinates, and the robot palm must
sit at the human wrist with the orientation of the human hand frame (wrist, index/middle/little
MCP; :func:`retarget.kinematics.hand_frame`), mapped to the palm body by the fixed rotation between
the same construction on the robot's links and the palm frame. Hand-only tracks have no wrist
trajectory: the arm is held at ``fixed_arm_qpos`` and each frame's keypoints are placed so that
their hand frame coincides with the robot's hand frame at that arm pose with the wrist joints at 0;
all 24 hand joints (wrist included) are then solved.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from retarget.config import RetargetConfig
from retarget.kinematics import (
    JointSpace,
    KinematicTree,
    build_tree,
    forward_kinematics,
    hand_frame,
    joint_space,
)
from retarget.objectives import Objective, make_objective
from retarget.robots import HUMAN_PALM_FRAME, Link, RobotSpec, get_robot


@struct.dataclass
class FrameTargets:
    """Solver targets of one frame (leading ``[T]`` / ``[B, T]`` axes for sequences).

    Attributes:
      vectors: ``[N, 3]`` target vectors (scaled human TSVs, or absolute positions), world frame.
      wrist_pos: ``[3]`` palm origin target (world); unused for hand-only tracks.
      wrist_rot: ``[3, 3]`` palm orientation target (world); unused for hand-only tracks.
    """

    vectors: jax.Array
    wrist_pos: jax.Array
    wrist_rot: jax.Array


@struct.dataclass
class RetargetProblem:
    """Static description of a retargeting problem (a pytree: pass it to jitted functions).

    Attributes:
      tree: kinematic tree carrying every link used.
      space: free variables, couplings and limits.
      palm_to_frame: ``[3, 3]`` rotation from the palm body frame to the robot hand frame.
      ref_palm_pos: ``[3]`` palm origin at the hand-only reference pose (fixed arm, hand at 0).
      ref_frame: ``[3, 3]`` robot hand frame at that pose (world).
      z_ref: ``[nz]`` free variables of that pose.
      scaling, huber_delta, alpha, wrist_pos_weight, wrist_rot_weight: ``[]`` weights.
    Static:
      objective: the objective (links and keypoints).
      robot: the robot spec.
      task_points / origin_points: tree point index of each vector's ends (-1: world origin).
      palm_point / palm_body: tree point and body index of the palm.
      frame_points: tree point indices of the robot hand-frame links.
      arm_vars: free-variable indices of the arm joints.
      use_wrist: whether a wrist trajectory drives the arm (else the arm is held fixed).
      jacobian_points: tree points whose Jacobians the objective needs.
    """

    tree: KinematicTree
    space: JointSpace
    palm_to_frame: jax.Array
    ref_palm_pos: jax.Array
    ref_frame: jax.Array
    z_ref: jax.Array
    scaling: jax.Array
    huber_delta: jax.Array
    alpha: jax.Array
    wrist_pos_weight: jax.Array
    wrist_rot_weight: jax.Array
    objective: Objective = struct.field(pytree_node=False)
    robot: RobotSpec = struct.field(pytree_node=False)
    task_points: tuple[int, ...] = struct.field(pytree_node=False)
    origin_points: tuple[int, ...] = struct.field(pytree_node=False)
    palm_point: int = struct.field(pytree_node=False)
    palm_body: int = struct.field(pytree_node=False)
    frame_points: tuple[int, ...] = struct.field(pytree_node=False)
    arm_vars: tuple[int, ...] = struct.field(pytree_node=False)
    use_wrist: bool = struct.field(pytree_node=False)
    jacobian_points: tuple[int, ...] = struct.field(pytree_node=False)


def build_problem(mj_model: mujoco.MjModel, config: RetargetConfig, use_wrist: bool) -> RetargetProblem:
    """Builds the retargeting problem of ``config.robot`` on ``mj_model``.

    Args:
      mj_model: a model containing the robot (its joints, bodies and sites by name).
      config: retargeting config.
      use_wrist: True when the human data has a world wrist trajectory (the arm follows it);
        False for hand-only tracks (the arm is held at ``config.fixed_arm_qpos``).

    Raises:
      ValueError: the model lacks a joint/link of the robot spec, or the config is inconsistent.
    """
    robot = get_robot(config.robot)
    objective = make_objective(config.objective, robot)
    palm = Link(robot.palm)
    links: list[Link] = []
    for link in (palm,) + tuple(robot.palm_frame_links) + objective.tasks + tuple(o for o in objective.origins if o):
        if link not in links:
            links.append(link)
    tree = build_tree(mj_model, robot.joints, links)
    space = joint_space(mj_model, robot.joints, config.coupling_tol)
    if len(config.fixed_arm_qpos) != len(robot.arm_joints):
        raise ValueError(
            f"fixed_arm_qpos needs {len(robot.arm_joints)} values ({robot.arm_joints}), got {config.fixed_arm_qpos}"
        )
    arm_vars = tuple(c for c, k in enumerate(space.free) if k < len(robot.arm_joints))
    lower, upper = np.array(space.lower), np.array(space.upper)
    q_ref = np.zeros(tree.nq)
    q_ref[: len(robot.arm_joints)] = config.fixed_arm_qpos
    z_ref = np.clip(np.array(space.from_q(jnp.asarray(q_ref))), lower, upper)
    if not use_wrist:
        arm = np.asarray(config.fixed_arm_qpos)
        lo_arm, hi_arm = lower[list(arm_vars)], upper[list(arm_vars)]
        if np.any(arm < lo_arm) or np.any(arm > hi_arm):
            raise ValueError(f"fixed_arm_qpos {tuple(arm)} outside the arm limits {list(zip(lo_arm, hi_arm))}")
        # the arm is held: a zero-width box freezes its variables in the solver
        lower[list(arm_vars)] = arm
        upper[list(arm_vars)] = arm
        space = space.replace(lower=jnp.asarray(lower), upper=jnp.asarray(upper))
    fk = forward_kinematics(tree, space.to_q(jnp.asarray(z_ref, jnp.float32)))
    frame_points = tuple(tree.point_index(l) for l in robot.palm_frame_links)
    palm_body = tree.body_index(robot.palm)
    ref_frame = hand_frame(fk.points[np.asarray(frame_points)])
    palm_to_frame = fk.xmat[palm_body].T @ ref_frame
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    task_points = tuple(tree.point_index(l) for l in objective.tasks)
    origin_points = tuple(-1 if o is None else tree.point_index(o) for o in objective.origins)
    palm_point = tree.point_index(palm)
    jacobian_points = tuple(sorted(set(task_points) | {o for o in origin_points if o >= 0} | {palm_point}))
    return RetargetProblem(
        tree=tree,
        space=space,
        palm_to_frame=f32(palm_to_frame),
        ref_palm_pos=f32(fk.points[tree.point_index(palm)]),
        ref_frame=f32(ref_frame),
        z_ref=f32(z_ref),
        scaling=f32(config.scaling if objective.scaled else 1.0),
        huber_delta=f32(config.huber_delta),
        alpha=f32(config.alpha),
        wrist_pos_weight=f32(config.wrist_pos_weight),
        wrist_rot_weight=f32(config.wrist_rot_weight),
        objective=objective,
        robot=robot,
        task_points=task_points,
        origin_points=origin_points,
        palm_point=palm_point,
        palm_body=palm_body,
        frame_points=frame_points,
        arm_vars=arm_vars,
        use_wrist=use_wrist,
        jacobian_points=jacobian_points,
    )


def to_world(problem: RetargetProblem, keypoints: jax.Array) -> jax.Array:
    """Keypoints as the solver sees them, world frame, ``[..., 21, 3]``.

    World keypoints (wrist tracks) are returned as they are; hand-only keypoints are moved so that
    each frame's hand frame coincides with the robot's reference hand frame (module docstring).
    """
    if problem.use_wrist:
        return keypoints
    frame = hand_frame(keypoints[..., np.asarray(HUMAN_PALM_FRAME), :])  # [..., 3, 3]
    local = jnp.einsum("...ki,...ij->...kj", keypoints - keypoints[..., :1, :], frame)
    return problem.ref_palm_pos + jnp.einsum("...kj,ij->...ki", local, problem.ref_frame)


def human_targets(problem: RetargetProblem, keypoints: jax.Array) -> FrameTargets:
    """Solver targets from human keypoints.

    Args:
      problem: the problem (its ``use_wrist`` decides the frame, see the module docstring).
      keypoints: ``[..., 21, 3]`` keypoints (metres, OpenPose order, right hand).

    Returns:
      FrameTargets with the same leading axes.
    """
    kp = to_world(problem, keypoints)
    obj = problem.objective
    tasks = kp[..., np.asarray(obj.human_tasks), :]
    origins = np.asarray(obj.human_origins)
    base = jnp.where(jnp.asarray(origins >= 0)[:, None], kp[..., np.maximum(origins, 0), :], 0.0)
    vectors = problem.scaling * (tasks - base)
    frame = hand_frame(kp[..., np.asarray(HUMAN_PALM_FRAME), :])
    wrist_rot = jnp.einsum("...ij,kj->...ik", frame, problem.palm_to_frame)  # frame @ palm_to_frame^T
    return FrameTargets(vectors=vectors, wrist_pos=kp[..., 0, :], wrist_rot=wrist_rot)


def robot_keypoint_vectors(problem: RetargetProblem, q: jax.Array) -> jax.Array:
    """The robot side of the objective at joints ``q`` ``[nq]``: ``[N, 3]`` vectors (world)."""
    fk = forward_kinematics(problem.tree, q)
    task = np.asarray(problem.task_points)
    origin = np.asarray(problem.origin_points)
    base = jnp.where(jnp.asarray(origin >= 0)[:, None], fk.points[np.maximum(origin, 0)], 0.0)
    return fk.points[task] - base


def align_to_robot(problem: RetargetProblem, keypoints, joint_frames=None):
    """Rigidly moves a sequence so its first frame's hand frame is the robot's reference one.

    For data in an uncalibrated frame (e.g. a camera frame without its camera-to-table transform):
    the whole sequence is rotated and translated together, so the wrist trajectory keeps its
    shape and the first frame starts at the robot's reference palm pose (fixed arm, hand at 0).

    Args:
      problem: the problem (its reference pose).
      keypoints: ``[T, 21, 3]`` keypoints.
      joint_frames: optional ``[T, 16, 4, 4]`` global joint frames in the same frame.

    Returns:
      ``(keypoints [T, 21, 3], joint_frames [T, 16, 4, 4] or None)`` as numpy arrays.
    """
    kp = np.asarray(keypoints, np.float32)
    R_h = np.asarray(hand_frame(jnp.asarray(kp[0, list(HUMAN_PALM_FRAME)])))
    R = np.asarray(problem.ref_frame) @ R_h.T
    w0 = kp[0, 0]
    p0 = np.asarray(problem.ref_palm_pos)
    kp_w = (kp - w0) @ R.T + p0
    if joint_frames is None:
        return kp_w, None
    jf = np.asarray(joint_frames, np.float32).copy()
    jf[..., :3, :3] = R @ jf[..., :3, :3]
    jf[..., :3, 3] = (jf[..., :3, 3] - w0) @ R.T + p0
    return kp_w, jf
