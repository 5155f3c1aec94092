"""Rotations and SE(3) helpers against scipy and hand-derived identities."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexmv_jax import rotations as R

RNG = np.random.default_rng(0)


def _random_quats(n):
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _scipy_mat(q_wxyz):
    return Rotation.from_quat(q_wxyz[:, [1, 2, 3, 0]]).as_matrix()


def test_quat_matrix_round_trip_matches_scipy():
    q = _random_quats(500)
    M = _scipy_mat(q)
    np.testing.assert_allclose(np.asarray(R.quat_to_mat(jnp.asarray(q))), M, atol=2e-6)
    q2 = np.asarray(R.mat_to_quat(jnp.asarray(M, jnp.float32)))
    assert np.all(q2[:, 0] >= 0)
    np.testing.assert_allclose(np.abs(np.sum(q2 * q, axis=1)), 1.0, atol=1e-6)


def test_log_exp_match_scipy_and_invert_each_other():
    q = _random_quats(500)
    M = _scipy_mat(q)
    w = np.asarray(R.so3_log(jnp.asarray(M, jnp.float32)))
    np.testing.assert_allclose(w, Rotation.from_matrix(M).as_rotvec(), atol=5e-6)
    np.testing.assert_allclose(np.asarray(R.so3_exp(jnp.asarray(w))), M, atol=2e-6)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-4, 0.5, np.pi - 1e-3, np.pi - 1e-6, np.pi])
def test_log_is_accurate_near_zero_and_pi(angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    M = Rotation.from_rotvec(axis * angle).as_matrix()
    w = np.asarray(R.so3_log(jnp.asarray(M, jnp.float32)), float)
    # At exactly pi, w and -w are the same rotation.
    err = min(np.abs(w - axis * angle).max(), np.abs(w + axis * angle).max())
    assert err < 2e-5, (angle, w)
    np.testing.assert_allclose(np.asarray(R.so3_exp(jnp.asarray(w, jnp.float32))), M, atol=2e-6)


def test_gradients_are_finite_at_identity():
    g1 = jax.grad(lambda v: jnp.sum(R.so3_exp(v)))(jnp.zeros(3))
    g2 = jax.grad(lambda M: jnp.sum(R.so3_log(M)))(jnp.eye(3))
    g3 = jax.grad(lambda q: jnp.sum(R.quat_to_axis_angle(q)))(jnp.array([1.0, 0, 0, 0]))
    for g in (g1, g2, g3):
        assert np.all(np.isfinite(np.asarray(g)))
    # d/dw of sum(exp(w)) at 0 is the sum of the skew generators' entries: (0, 0, 0).
    np.testing.assert_allclose(np.asarray(g1), 0.0, atol=1e-6)


def test_quaternion_algebra():
    a, b = _random_quats(2)
    v = RNG.normal(size=3)
    ab = np.asarray(R.quat_mul(jnp.asarray(a), jnp.asarray(b)))
    np.testing.assert_allclose(_scipy_mat(ab[None])[0], _scipy_mat(a[None])[0] @ _scipy_mat(b[None])[0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(R.quat_rotate(jnp.asarray(a), jnp.asarray(v))), _scipy_mat(a[None])[0] @ v, atol=1e-6)
    ident = np.asarray(R.quat_mul(jnp.asarray(a), R.quat_inv(jnp.asarray(a))))
    np.testing.assert_allclose(np.abs(ident), [1, 0, 0, 0], atol=1e-6)
    w = np.asarray(R.quat_to_axis_angle(jnp.asarray(a)))
    np.testing.assert_allclose(np.abs(np.asarray(R.axis_angle_to_quat(jnp.asarray(w))) @ a), 1.0, atol=1e-6)


def test_slerp_midpoint_halves_the_angle():
    a = np.array([1.0, 0, 0, 0])
    b = np.asarray(R.axis_angle_to_quat(jnp.array([0.0, 0.0, 1.2])))
    mid = R.quat_slerp(jnp.asarray(a), jnp.asarray(b), 0.5)
    np.testing.assert_allclose(np.asarray(R.quat_to_axis_angle(mid)), [0, 0, 0.6], atol=1e-6)


def test_unwrap_makes_a_rotation_through_pi_continuous():
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    angles = np.linspace(0.0, 3.0 * np.pi, 200)
    M = Rotation.from_rotvec(axis[None] * angles[:, None]).as_matrix()
    w = R.so3_log(jnp.asarray(M, jnp.float32))
    raw_step = np.linalg.norm(np.diff(np.asarray(w), axis=0), axis=1).max()
    u = np.asarray(R.unwrap_axis_angle(w))
    assert raw_step > 5.0  # the log jumps where the angle passes pi
    assert np.linalg.norm(np.diff(u, axis=0), axis=1).max() < 0.1
    np.testing.assert_allclose(u, axis[None] * angles[:, None], atol=1e-4)
    np.testing.assert_allclose(np.asarray(R.so3_exp(jnp.asarray(u))), M, atol=1e-5)


def test_orthonormalize_projects_to_nearest_rotation():
    M = _scipy_mat(_random_quats(50))
    noisy = M + 0.01 * RNG.normal(size=M.shape)
    P = np.asarray(R.orthonormalize(jnp.asarray(noisy, jnp.float32)))
    assert np.asarray(R.orthonormality_error(jnp.asarray(P))).max() < 2e-6
    assert np.all(np.linalg.det(P) > 0)
    # Nearest in Frobenius norm: the polar factor U V^T from the SVD.
    U, _, Vt = np.linalg.svd(noisy)
    np.testing.assert_allclose(P, U @ Vt, atol=2e-5)
    reflection = np.diag([1.0, 1.0, -1.0])
    Pr = np.asarray(R.orthonormalize(jnp.asarray(reflection)))
    assert np.linalg.det(Pr) > 0
    assert float(R.orthonormality_error(jnp.asarray(noisy[0], jnp.float32))) > 1e-3


def test_se3_helpers_batch_over_leading_axes():
    q = _random_quats(6).reshape(2, 3, 4)
    t = RNG.normal(size=(2, 3, 3))
    T = R.se3_from_pos_quat(jnp.asarray(t), jnp.asarray(q))
    assert T.shape == (2, 3, 4, 4)
    Ti = R.se3_inverse(T)
    np.testing.assert_allclose(np.asarray(T @ Ti), np.broadcast_to(np.eye(4), (2, 3, 4, 4)), atol=1e-5)
    p = RNG.normal(size=(2, 3, 5, 3))
    back = R.se3_apply(Ti, R.se3_apply(T, jnp.asarray(p)))
    np.testing.assert_allclose(np.asarray(back), p, atol=1e-5)
    xi = R.se3_log(T)
    np.testing.assert_allclose(np.asarray(R.se3_exp(xi)), np.asarray(T), atol=1e-5)
    pos, quat = R.se3_to_pos_quat(T)
    np.testing.assert_allclose(np.asarray(pos), t, atol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(quat) * q, -1)), 1.0, atol=1e-5)
    mid = R.se3_interpolate(T[0, 0], T[0, 1], 0.0)
    np.testing.assert_allclose(np.asarray(mid), np.asarray(T[0, 0]), atol=1e-5)


def test_mirror_matrix_is_a_reflection():
    M = np.asarray(R.mirror_matrix(jnp.array([0.0, 0.0, 2.0])))
    np.testing.assert_allclose(M, np.diag([1.0, 1.0, -1.0]), atol=1e-7)
