"""Differentiable minimum-jerk (quintic) splines through via points, with analytic derivatives.

The minimum-jerk trajectory through via points (Todorov & Jordan 1998, as DexMV's
``misc/min_jerk.py``) is, between consecutive via points, a quintic polynomial; at interior via
points velocity, acceleration, jerk and snap are continuous, and the end points have the given
velocity and acceleration (0 by default, as DexMV). Each segment is written in quintic Hermite form
``(p0, v0, a0, p1, v1, a1)``; the unknown knot velocities and accelerations solve the 2N x 2N
linear system of jerk/snap continuity, so the whole spline is a linear, differentiable function of
the via points (and of the knot times). Evaluation returns position, velocity and acceleration from
the polynomial itself (DexMV instead linearly interpolated velocities between via points).

Everything is ``jnp``; batch with ``vmap`` (or pass extra trailing feature axes: points are
``[N, D]``).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class MinJerkSpline:
    """A fitted spline.

    Attributes:
      times: ``[N]`` increasing knot times (s).
      points: ``[N, D]`` via points.
      vel: ``[N, D]`` velocities at the knots.
      acc: ``[N, D]`` accelerations at the knots.
    """

    times: jax.Array
    points: jax.Array
    vel: jax.Array
    acc: jax.Array


def _end_terms(h: jax.Array):
    """Jerk and snap at the start (s=0) and end (s=1) of a quintic Hermite segment.

    Returns four ``[S, 6]`` rows of coefficients on ``(p0, p1, v0, v1, a0, a1)`` (times ``h``).
    """
    h1, h2, h3, h4 = h, h * h, h**3, h**4
    one = jnp.ones_like(h)

    def row(dp, v0, v1, a0, a1, power):
        scale = 1.0 / (h3 if power == 3 else h4)
        return jnp.stack([-dp * one, dp * one, v0 * h1, v1 * h1, a0 * h2, a1 * h2], -1) * scale[:, None]

    jerk0 = row(60.0, -36.0, -24.0, -9.0, 3.0, 3)
    jerk1 = row(60.0, -24.0, -36.0, -3.0, 9.0, 3)
    snap0 = row(-360.0, 192.0, 168.0, 36.0, -24.0, 4)
    snap1 = row(360.0, -168.0, -192.0, -24.0, 36.0, 4)
    return jerk0, jerk1, snap0, snap1


def fit_min_jerk(
    times: jax.Array,
    points: jax.Array,
    start_vel: jax.Array | None = None,
    start_acc: jax.Array | None = None,
    end_vel: jax.Array | None = None,
    end_acc: jax.Array | None = None,
) -> MinJerkSpline:
    """Fits the minimum-jerk spline through ``points`` at ``times``.

    Args:
      times: ``[N]`` strictly increasing knot times, N >= 2.
      points: ``[N, D]`` via points.
      start_vel, start_acc, end_vel, end_acc: ``[D]`` boundary derivatives (default 0).

    Returns:
      The spline (knot velocities and accelerations filled in).
    """
    times = jnp.asarray(times)
    points = jnp.asarray(points)
    if times.ndim != 1 or points.ndim != 2 or points.shape[0] != times.shape[0]:
        raise ValueError(f"need times [N] and points [N, D], got {times.shape} and {points.shape}")
    n, dim = points.shape
    if n < 2:
        raise ValueError(f"a spline needs at least 2 via points, got {n}")
    zero = jnp.zeros(dim, points.dtype)
    bc = [zero if x is None else jnp.asarray(x, points.dtype) for x in (start_vel, start_acc, end_vel, end_acc)]
    h = jnp.diff(times)
    jerk0, jerk1, snap0, snap1 = _end_terms(h)
    # unknowns u = [v_0..v_{n-1}, a_0..a_{n-1}]; rows: 4 boundary, then 2 per interior knot
    M = jnp.zeros((2 * n, 2 * n), points.dtype)
    R = jnp.zeros((2 * n, n), points.dtype)
    M = M.at[0, 0].set(1.0).at[1, n].set(1.0).at[2, n - 1].set(1.0).at[3, 2 * n - 1].set(1.0)
    rhs_bc = jnp.zeros((2 * n, dim), points.dtype)
    rhs_bc = rhs_bc.at[0].set(bc[0]).at[1].set(bc[1]).at[2].set(bc[2]).at[3].set(bc[3])
    if n > 2:
        i = jnp.arange(1, n - 1)  # interior knots
        left, right = i - 1, i  # segment before / after knot i
        for k, (end, start) in enumerate(((jerk1, jerk0), (snap1, snap0))):
            rows = 4 + 2 * (i - 1) + k
            # end of the left segment minus start of the right one = 0
            a, b = end[left], start[right]
            # p terms -> R (moved to the right-hand side with a minus sign)
            R = R.at[rows, i - 1].add(-a[:, 0]).at[rows, i].add(-a[:, 1])
            R = R.at[rows, i].add(b[:, 0]).at[rows, i + 1].add(b[:, 1])
            M = M.at[rows, i - 1].add(a[:, 2]).at[rows, i].add(a[:, 3])
            M = M.at[rows, n + i - 1].add(a[:, 4]).at[rows, n + i].add(a[:, 5])
            M = M.at[rows, i].add(-b[:, 2]).at[rows, i + 1].add(-b[:, 3])
            M = M.at[rows, n + i].add(-b[:, 4]).at[rows, n + i + 1].add(-b[:, 5])
    u = jnp.linalg.solve(M, R @ points + rhs_bc)
    return MinJerkSpline(times=times, points=points, vel=u[:n], acc=u[n:])


def evaluate(spline: MinJerkSpline, t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Position, velocity and acceleration at query times ``t`` ``[M]`` (clamped to the knots).

    Returns:
      ``(pos [M, D], vel [M, D], acc [M, D])``.
    """
    times = spline.times
    n = times.shape[0]
    t = jnp.clip(jnp.asarray(t, times.dtype), times[0], times[-1])
    k = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, n - 2)
    h = (times[k + 1] - times[k])[:, None]
    s = ((t - times[k])[:, None]) / h
    p0, p1 = spline.points[k], spline.points[k + 1]
    V0, V1 = spline.vel[k] * h, spline.vel[k + 1] * h
    A0, A1 = spline.acc[k] * h * h, spline.acc[k + 1] * h * h
    dp = p1 - p0
    c0, c1, c2 = p0, V0, 0.5 * A0
    c3 = 10 * dp - 6 * V0 - 4 * V1 - 1.5 * A0 + 0.5 * A1
    c4 = -15 * dp + 8 * V0 + 7 * V1 + 1.5 * A0 - A1
    c5 = 6 * dp - 3 * V0 - 3 * V1 - 0.5 * A0 + 0.5 * A1
    pos = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    vel = (c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / h
    acc = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / (h * h)
    return pos, vel, acc


def num_samples(num_frames: int, fps: float, dt: float) -> int:
    """Samples of a ``num_frames`` clip at video rate ``fps`` resampled every ``dt`` seconds.

    ``floor((num_frames - 1) / (fps * dt)) + 1``, computed with a small tolerance so that exact
    ratios are not lost to rounding (DexMV's ``(N-1)*0.04 // 0.01 + 1`` gives 484 for N = 122 at
    25 Hz because of rounding; this gives 485, the last sample on the last frame).
    """
    if num_frames < 2 or fps <= 0 or dt <= 0:
        raise ValueError(f"need num_frames >= 2, fps > 0, dt > 0; got {num_frames}, {fps}, {dt}")
    return int(math.floor((num_frames - 1) / (fps * dt) + 1e-6)) + 1


def resample(points: jax.Array, fps: float, dt: float) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Min-jerk fit of frames at ``fps`` and resampling every ``dt`` (e.g. 25 Hz -> 100 Hz).

    Args:
      points: ``[N, D]`` frames at the video rate.
      fps: video rate (Hz).
      dt: output period (s).

    Returns:
      ``(t [M], pos [M, D], vel [M, D], acc [M, D])`` with ``M = num_samples(N, fps, dt)``.
    """
    n = points.shape[0]
    times = jnp.arange(n, dtype=points.dtype) / fps
    spline = fit_min_jerk(times, points)
    t = jnp.arange(num_samples(n, fps, dt), dtype=points.dtype) * dt
    pos, vel, acc = evaluate(spline, t)
    return t, pos, vel, acc
