"""Rotations and rigid transforms in pure ``jnp``, batched over any leading axes.

Conventions (see ``docs/conventions.md``): quaternions are ``(w, x, y, z)``; rotation matrices act
on column vectors (``p_world = R @ p_local``); axis-angle vectors ``w = angle * axis`` are the
so(3) coordinates of :func:`so3_exp` / :func:`so3_log`; poses are 4x4 homogeneous matrices.

Every function accepts arrays with arbitrary leading batch axes (``[..., 4]``, ``[..., 3, 3]``,
``[..., 4, 4]``) and is safe to ``jit``, ``vmap`` and differentiate: the small-angle and
near-pi branches are selected with ``jnp.where`` on guarded inputs, so no NaN leaks into gradients.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# Below this angle (rad) the Taylor expansions are used: their truncation error is O(theta^4)
# ~ 1e-12 here, while the closed forms lose digits to cancellation.
_SMALL_ANGLE = 1e-3


def _safe_norm(v: jax.Array, axis: int = -1, keepdims: bool = False) -> jax.Array:
    """Euclidean norm whose gradient is finite (zero) at the origin."""
    sq = jnp.sum(v * v, axis=axis, keepdims=keepdims)
    pos = sq > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def normalize(v: jax.Array, axis: int = -1, eps: float = 1e-12) -> jax.Array:
    """Unit vectors along ``axis``; zero vectors stay zero."""
    n = _safe_norm(v, axis=axis, keepdims=True)
    return v / jnp.maximum(n, eps)


# ---------------------------------------------------------------------------------------------
# Quaternions (w, x, y, z)
# ---------------------------------------------------------------------------------------------


def quat_normalize(q: jax.Array) -> jax.Array:
    """Unit quaternions ``[..., 4]``."""
    return normalize(q)


def quat_canonical(q: jax.Array) -> jax.Array:
    """Picks the sign with ``w >= 0`` (both ``q`` and ``-q`` are the same rotation)."""
    return jnp.where(q[..., :1] < 0.0, -q, q)


def quat_conj(q: jax.Array) -> jax.Array:
    """Conjugate ``[..., 4]``; the inverse of a unit quaternion."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


quat_inv = quat_conj


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``); broadcasts ``[..., 4]``."""
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_rotate(q: jax.Array, v: jax.Array) -> jax.Array:
    """Rotates vectors ``v [..., 3]`` by unit quaternions ``q [..., 4]``."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_to_mat(q: jax.Array) -> jax.Array:
    """Unit quaternions ``[..., 4]`` -> rotation matrices ``[..., 3, 3]``."""
    q = quat_normalize(q)
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def mat_to_quat(R: jax.Array) -> jax.Array:
    """Rotation matrices ``[..., 3, 3]`` -> unit quaternions ``[..., 4]`` with ``w >= 0``.

    Shepperd's method: of the four algebraically equivalent formulas the one with the largest
    pivot is used, so the result is accurate for every rotation, including angles near pi.
    """
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    pivots = jnp.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22],
        axis=-1,
    )
    cands = jnp.stack(
        [
            jnp.stack([pivots[..., 0], m21 - m12, m02 - m20, m10 - m01], axis=-1),
            jnp.stack([m21 - m12, pivots[..., 1], m10 + m01, m02 + m20], axis=-1),
            jnp.stack([m02 - m20, m10 + m01, pivots[..., 2], m21 + m12], axis=-1),
            jnp.stack([m10 - m01, m02 + m20, m21 + m12, pivots[..., 3]], axis=-1),
        ],
        axis=-2,
    )
    best = jnp.argmax(pivots, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return quat_canonical(quat_normalize(q))


def quat_to_axis_angle(q: jax.Array) -> jax.Array:
    """Unit quaternions ``[..., 4]`` -> axis-angle ``[..., 3]`` with angle in ``[0, pi]``."""
    q = quat_canonical(quat_normalize(q))
    w = q[..., :1]
    v = q[..., 1:]
    n = _safe_norm(v, keepdims=True)
    small = n < 0.5 * _SMALL_ANGLE
    n_safe = jnp.where(small, 1.0, n)
    # 2*atan2(n, w)/n -> 2/w (1 - n^2/(3 w^2)) as n -> 0 (w ~ 1 there).
    w_safe = jnp.where(small, w, 1.0)
    factor = jnp.where(
        small,
        2.0 / w_safe * (1.0 - n * n / (3.0 * w_safe * w_safe)),
        2.0 * jnp.arctan2(n_safe, w) / n_safe,
    )
    return v * factor


def axis_angle_to_quat(w: jax.Array) -> jax.Array:
    """Axis-angle ``[..., 3]`` -> unit quaternions ``[..., 4]``."""
    theta = _safe_norm(w, keepdims=True)
    small = theta < _SMALL_ANGLE
    t = jnp.where(small, 1.0, theta)
    # sin(theta/2)/theta -> 1/2 - theta^2/48 as theta -> 0.
    k = jnp.where(small, 0.5 - theta * theta / 48.0, jnp.sin(0.5 * t) / t)
    return jnp.concatenate([jnp.cos(0.5 * theta), k * w], axis=-1)


def quat_slerp(a: jax.Array, b: jax.Array, t: jax.Array) -> jax.Array:
    """Spherical interpolation from ``a`` (t=0) to ``b`` (t=1) along the shorter arc.

    Args:
      a, b: ``[..., 4]`` unit quaternions.
      t: ``[...]`` interpolation parameter (broadcast against the batch axes).
    """
    a = quat_normalize(a)
    b = quat_normalize(b)
    b = jnp.where(jnp.sum(a * b, axis=-1, keepdims=True) < 0.0, -b, b)
    rel = quat_mul(quat_conj(a), b)
    t = jnp.asarray(t, dtype=a.dtype)[..., None]
    return quat_normalize(quat_mul(a, axis_angle_to_quat(t * quat_to_axis_angle(rel))))


# ---------------------------------------------------------------------------------------------
# so(3)
# ---------------------------------------------------------------------------------------------


def skew(v: jax.Array) -> jax.Array:
    """Cross-product matrices ``[..., 3, 3]`` with ``skew(a) @ b == cross(a, b)``."""
    x, y, z = jnp.moveaxis(v, -1, 0)
    zero = jnp.zeros_like(x)
    return jnp.stack(
        [
            jnp.stack([zero, -z, y], axis=-1),
            jnp.stack([z, zero, -x], axis=-1),
            jnp.stack([-y, x, zero], axis=-1),
        ],
        axis=-2,
    )


def vee(S: jax.Array) -> jax.Array:
    """Inverse of :func:`skew` on the skew part of ``S [..., 3, 3]``."""
    return 0.5 * jnp.stack(
        [S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]],
        axis=-1,
    )


def so3_exp(w: jax.Array) -> jax.Array:
    """Axis-angle ``[..., 3]`` -> rotation matrices ``[..., 3, 3]`` (Rodrigues)."""
    theta = _safe_norm(w, keepdims=True)[..., None]
    small = theta < _SMALL_ANGLE
    t = jnp.where(small, 1.0, theta)
    t2 = theta * theta
    a = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / (t * t))
    K = skew(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + a * K + b * (K @ K)


def so3_log(R: jax.Array) -> jax.Array:
    """Rotation matrices ``[..., 3, 3]`` -> axis-angle ``[..., 3]`` with angle in ``[0, pi]``.

    Goes through :func:`mat_to_quat`, which stays accurate near pi where the trace formula
    ``arccos((tr R - 1) / 2)`` loses the axis.
    """
    return quat_to_axis_angle(mat_to_quat(R))


def rotation_angle(R: jax.Array) -> jax.Array:
    """Rotation angle in ``[0, pi]`` of ``R [..., 3, 3]``."""
    return _safe_norm(so3_log(R))


def axis_angle_to_mat(w: jax.Array) -> jax.Array:
    """Alias of :func:`so3_exp`."""
    return so3_exp(w)


def mat_to_axis_angle(R: jax.Array) -> jax.Array:
    """Alias of :func:`so3_log`."""
    return so3_log(R)


def rot_x(angle: jax.Array) -> jax.Array:
    """Rotations about the x axis, ``[..., 3, 3]`` for ``angle [...]``."""
    angle = jnp.asarray(angle)
    return so3_exp(angle[..., None] * jnp.array([1.0, 0.0, 0.0], dtype=angle.dtype))


def rot_y(angle: jax.Array) -> jax.Array:
    """Rotations about the y axis, ``[..., 3, 3]`` for ``angle [...]``."""
    angle = jnp.asarray(angle)
    return so3_exp(angle[..., None] * jnp.array([0.0, 1.0, 0.0], dtype=angle.dtype))


def rot_z(angle: jax.Array) -> jax.Array:
    """Rotations about the z axis, ``[..., 3, 3]`` for ``angle [...]``."""
    angle = jnp.asarray(angle)
    return so3_exp(angle[..., None] * jnp.array([0.0, 0.0, 1.0], dtype=angle.dtype))


def unwrap_axis_angle(w: jax.Array, axis: int = 0) -> jax.Array:
    """Makes a sequence of axis-angle vectors continuous across the pi boundary.

    :func:`so3_log` returns angles in ``[0, pi]``, so a rotation passing through pi flips
    its axis (``w`` jumps to about ``-w``). Each vector ``theta * a`` is replaced by the
    equivalent ``(theta + 2 pi k) * a`` (any integer ``k``, negative ones flip the axis)
    closest to the previous unwrapped vector.

    Args:
      w: ``[..., T, ..., 3]`` axis-angle sequence; time runs along ``axis``.
      axis: the time axis.

    Returns:
      Same shape; represents the same rotations frame by frame.
    """
    w = jnp.moveaxis(w, axis, 0)

    def step(prev, cur):
        theta = _safe_norm(cur, keepdims=True)
        prev_norm = _safe_norm(prev, keepdims=True)
        # At theta ~ 0 the axis is undefined; any axis works, and prev's keeps the path smooth.
        axis_dir = jnp.where(
            theta > 1e-9,
            cur / jnp.maximum(theta, 1e-12),
            prev / jnp.maximum(prev_norm, 1e-12),
        )
        s = jnp.sum(prev * axis_dir, axis=-1, keepdims=True)
        k = jnp.round((s - theta) / (2.0 * jnp.pi))
        out = (theta + 2.0 * jnp.pi * k) * axis_dir
        return out, out

    first = w[0]
    _, rest = jax.lax.scan(step, first, w[1:])
    out = jnp.concatenate([first[None], rest], axis=0)
    return jnp.moveaxis(out, 0, axis)


# ---------------------------------------------------------------------------------------------
# Orthonormalisation
# ---------------------------------------------------------------------------------------------


def orthonormalize(R: jax.Array) -> jax.Array:
    """Nearest rotation (Frobenius norm) to each ``[..., 3, 3]`` matrix, via SVD.

    A reflection (det < 0) is mapped to the nearest proper rotation by flipping the
    singular vector of the smallest singular value.
    """
    U, _, Vt = jnp.linalg.svd(R)
    d = jnp.sign(jnp.linalg.det(U @ Vt))
    d = jnp.where(d == 0.0, 1.0, d)
    D = jnp.concatenate([jnp.ones(R.shape[:-2] + (2,), R.dtype), d[..., None]], axis=-1)
    return (U * D[..., None, :]) @ Vt


def orthonormality_error(R: jax.Array) -> jax.Array:
    """``max |R R^T - I|`` per matrix, ``[...]`` for ``R [..., 3, 3]``."""
    eye = jnp.eye(3, dtype=R.dtype)
    return jnp.max(jnp.abs(R @ jnp.swapaxes(R, -1, -2) - eye), axis=(-2, -1))


# ---------------------------------------------------------------------------------------------
# SE(3) as 4x4 matrices
# ---------------------------------------------------------------------------------------------


def se3(R: jax.Array, t: jax.Array) -> jax.Array:
    """Builds poses ``[..., 4, 4]`` from ``R [..., 3, 3]`` and ``t [..., 3]`` (broadcasting)."""
    R = jnp.asarray(R)
    t = jnp.asarray(t)
    batch = jnp.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    dtype = jnp.result_type(R, t)
    R = jnp.broadcast_to(R, batch + (3, 3)).astype(dtype)
    t = jnp.broadcast_to(t, batch + (3,)).astype(dtype)
    top = jnp.concatenate([R, t[..., None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype), batch + (1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def se3_from_pos_quat(pos: jax.Array, quat: jax.Array) -> jax.Array:
    """Poses ``[..., 4, 4]`` from positions ``[..., 3]`` and wxyz quaternions ``[..., 4]``."""
    return se3(quat_to_mat(quat), pos)


def se3_to_pos_quat(T: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Poses ``[..., 4, 4]`` -> (positions ``[..., 3]``, wxyz quaternions ``[..., 4]``)."""
    return T[..., :3, 3], mat_to_quat(T[..., :3, :3])


def se3_inverse(T: jax.Array) -> jax.Array:
    """Inverse of rigid transforms ``[..., 4, 4]`` (uses ``R^T``, not a general inverse)."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = jnp.swapaxes(R, -1, -2)
    return se3(Rt, -jnp.einsum("...ij,...j->...i", Rt, t))


def se3_apply(T: jax.Array, p: jax.Array) -> jax.Array:
    """Applies ``T [..., 4, 4]`` to points ``p [..., N, 3]`` (or ``[..., 3]`` with ``T [..., 4, 4]``).

    ``T``'s batch axes must broadcast against ``p``'s batch axes (without the point axis
    when ``p`` has one more axis than ``T``'s batch).
    """
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    if p.ndim == T.ndim:  # a point axis: [..., N, 3] with T [..., 4, 4]
        return jnp.einsum("...ij,...nj->...ni", R, p) + t[..., None, :]
    return jnp.einsum("...ij,...j->...i", R, p) + t


def se3_rotate(T: jax.Array, v: jax.Array) -> jax.Array:
    """Rotates direction vectors by the rotation part of ``T`` (same shape rules as se3_apply)."""
    R = T[..., :3, :3]
    if v.ndim == T.ndim:
        return jnp.einsum("...ij,...nj->...ni", R, v)
    return jnp.einsum("...ij,...j->...i", R, v)


def se3_exp(xi: jax.Array) -> jax.Array:
    """Twists ``[..., 6]`` = (rho, w) -> poses ``[..., 4, 4]`` (the SE(3) exponential)."""
    rho, w = xi[..., :3], xi[..., 3:]
    theta = _safe_norm(w, keepdims=True)[..., None]
    small = theta < _SMALL_ANGLE
    t = jnp.where(small, 1.0, theta)
    t2 = theta * theta
    b = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / (t * t))
    c = jnp.where(small, 1.0 / 6.0 - t2 / 120.0, (t - jnp.sin(t)) / (t * t * t))
    K = skew(w)
    V = jnp.eye(3, dtype=xi.dtype) + b * K + c * (K @ K)
    return se3(so3_exp(w), jnp.einsum("...ij,...j->...i", V, rho))


def se3_log(T: jax.Array) -> jax.Array:
    """Poses ``[..., 4, 4]`` -> twists ``[..., 6]`` = (rho, w), inverse of :func:`se3_exp`."""
    w = so3_log(T[..., :3, :3])
    theta = _safe_norm(w, keepdims=True)[..., None]
    small = theta < _SMALL_ANGLE
    t = jnp.where(small, 1.0, theta)
    t2 = theta * theta
    # V^-1 = I - K/2 + d K^2 with d = (1 - (t sin t) / (2 (1 - cos t))) / t^2 -> 1/12 + t^2/720.
    d = jnp.where(
        small,
        1.0 / 12.0 + t2 / 720.0,
        (1.0 - (t * jnp.sin(t)) / (2.0 * (1.0 - jnp.cos(t)))) / (t * t),
    )
    K = skew(w)
    Vinv = jnp.eye(3, dtype=T.dtype) - 0.5 * K + d * (K @ K)
    rho = jnp.einsum("...ij,...j->...i", Vinv, T[..., :3, 3])
    return jnp.concatenate([rho, w], axis=-1)


def se3_interpolate(A: jax.Array, B: jax.Array, s: jax.Array) -> jax.Array:
    """Interpolates poses: position linearly, rotation along the geodesic (slerp).

    Args:
      A, B: ``[..., 4, 4]`` poses at s=0 and s=1.
      s: ``[...]`` interpolation parameter.
    """
    s = jnp.asarray(s, dtype=A.dtype)
    RA = A[..., :3, :3]
    rel = so3_log(jnp.swapaxes(RA, -1, -2) @ B[..., :3, :3])
    R = RA @ so3_exp(s[..., None] * rel)
    t = A[..., :3, 3] + s[..., None] * (B[..., :3, 3] - A[..., :3, 3])
    return se3(R, t)


def orthonormalize_pose(T: jax.Array) -> jax.Array:
    """Replaces the rotation block of ``T [..., 4, 4]`` by its nearest rotation."""
    return se3(orthonormalize(T[..., :3, :3]), T[..., :3, 3])


def mirror_matrix(normal: jax.Array) -> jax.Array:
    """Householder reflections ``I - 2 n n^T`` ``[..., 3, 3]`` across planes with normals ``[..., 3]``."""
    n = normalize(normal)
    return jnp.eye(3, dtype=n.dtype) - 2.0 * n[..., :, None] * n[..., None, :]
