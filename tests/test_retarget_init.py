"""q0 heuristics: keypoint bone angles and MANO-frame projection onto the robot joint axes."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from retarget import synthetic
from retarget.config import default_config
from retarget.init import MANO_PARENTS, _twist, arm_q0, keypoint_q0, mano_q0
from retarget.problem import build_problem
from retarget.robots import ADROIT, gymnasium_adroit_model

J = ADROIT.joints


@pytest.fixture(scope="module")
def model():
    return gymnasium_adroit_model()


@pytest.fixture(scope="module")
def hand_problem(model):
    return build_problem(model, default_config(), use_wrist=False)


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_twist_of_pure_and_orthogonal_rotations():
    a = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    for angle in (-2.5, -0.4, 0.0, 0.7, 3.0):
        assert float(_twist(jnp.asarray(_rot(a, angle)), jnp.asarray(a))) == pytest.approx(angle, abs=1e-5)
    # a rotation about a perpendicular axis has no twist about a
    b = np.cross(a, [1.0, 0.0, 0.0])
    assert float(_twist(jnp.asarray(_rot(b, 0.8)), jnp.asarray(a))) == pytest.approx(0.0, abs=1e-6)


def test_keypoint_q0_recovers_finger_flexion(model, hand_problem):
    rng = np.random.default_rng(0)
    n = 16
    q = np.zeros((n, 30))
    for f in ("FF", "MF", "RF", "LF"):
        q[:, J.index(f + "J2")] = rng.uniform(0.0, 1.4, n)
        q[:, J.index(f + "J1")] = rng.uniform(0.0, 1.3, n)
    q = np.asarray(hand_problem.space.project(jnp.asarray(q)))  # J0 follows J1
    kp = synthetic.robot_keypoints(model, ADROIT, jnp.asarray(q, jnp.float32))
    q0 = np.asarray(jax.jit(lambda k: keypoint_q0(hand_problem, k))(kp))
    flex = [J.index(f + j) for f in ("FF", "MF", "RF", "LF") for j in ("J2", "J1", "J0")]
    np.testing.assert_allclose(q0[:, flex], q[:, flex], atol=0.05)
    # the arm of a hand-only problem is the fixed arm
    np.testing.assert_allclose(q0[:, :6], 0.0, atol=1e-6)
    # the result respects the couplings and the limits
    np.testing.assert_allclose(q0, np.asarray(hand_problem.space.project(jnp.asarray(q0))), atol=1e-5)


def test_mano_q0_projects_joint_rotations(model, hand_problem):
    """Synthetic MANO frames with one rotation per joint frame about DexMV's axis."""
    rng = np.random.default_rng(1)
    table = dict(ADROIT.mano_projection)
    # one joint per MANO frame (a frame carrying two joints gets its flexion only)
    chosen = ["THJ3", "THJ1", "THJ0", "FFJ2", "FFJ1", "FFJ0", "MFJ2", "MFJ1", "MFJ0",
              "RFJ2", "RFJ1", "RFJ0", "LFJ2", "LFJ1", "LFJ0"]
    angles = {name: rng.uniform(0.05, 0.6) for name in chosen}
    angles["THJ0"] = -angles["THJ0"]  # THJ0 bends negative on Adroit
    R = [_rot(rng.normal(size=3), 1.0)]  # arbitrary global wrist orientation
    by_frame = {table[name][0]: name for name in chosen}
    for f in range(1, 16):
        name = by_frame[f]
        R.append(R[MANO_PARENTS[f]] @ _rot(table[name][1], angles[name]))
    frames = np.tile(np.eye(4), (16, 1, 1))
    frames[:, :3, :3] = np.stack(R)
    kp = synthetic.robot_keypoints(model, ADROIT, jnp.zeros((1, 30)))[0]
    q0 = np.asarray(mano_q0(hand_problem, kp, jnp.asarray(frames, jnp.float32)))
    expected = np.zeros(30)
    for name, a in angles.items():
        expected[J.index(name)] = a
    expected = np.asarray(hand_problem.space.project(jnp.asarray(expected)))
    for name in chosen:
        assert q0[J.index(name)] == pytest.approx(expected[J.index(name)], abs=1e-4), name


def test_arm_q0_moves_the_palm_onto_the_wrist(model):
    problem = build_problem(model, dataclasses.replace(default_config()), use_wrist=True)
    rng = np.random.default_rng(2)
    q = np.zeros((8, 30))
    q[:, 0] = rng.uniform(-0.2, 0.2, 8)  # ARTx
    q[:, 1] = rng.uniform(0.02, 0.18, 8)  # ARTy
    q[:, 2] = rng.uniform(-0.2, 0.4, 8)  # ARTz
    kp = synthetic.robot_keypoints(model, ADROIT, jnp.asarray(q, jnp.float32))
    arm = np.asarray(arm_q0(problem, kp))
    np.testing.assert_allclose(arm[:, :3], q[:, :3], atol=1e-4)
    np.testing.assert_allclose(arm[:, 3:], 0.0, atol=1e-3)
