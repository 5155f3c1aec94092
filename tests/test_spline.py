"""Minimum-jerk spline: interpolation, boundary conditions, analytic derivatives, optimality."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from retarget import spline


@pytest.fixture(scope="module", autouse=True)
def x64():
    # finite differences need double precision; the spline itself is dtype-generic
    with jax.enable_x64(True):
        yield


def _random_spline(n=9, d=3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.02, 0.06, n - 1))])
    p = rng.normal(size=(n, d))
    return t, p, spline.fit_min_jerk(jnp.asarray(t), jnp.asarray(p))


def test_interpolates_via_points_with_zero_end_derivatives():
    t, p, sp = _random_spline()
    pos, vel, acc = spline.evaluate(sp, jnp.asarray(t))
    np.testing.assert_allclose(np.asarray(pos), p, atol=1e-10)
    for x in (vel, acc):
        np.testing.assert_allclose(np.asarray(x)[[0, -1]], 0.0, atol=1e-8)


def test_derivatives_match_finite_differences():
    t, p, sp = _random_spline()
    tq = np.linspace(t[0] + 1e-3, t[-1] - 1e-3, 501)
    h = 1e-6
    ev = lambda x: [np.asarray(a) for a in spline.evaluate(sp, jnp.asarray(x))]
    pos, vel, acc = ev(tq)
    pp, vp, _ = ev(tq + h)
    pm, vm, _ = ev(tq - h)
    np.testing.assert_allclose((pp - pm) / (2 * h), vel, rtol=1e-6, atol=1e-6 * np.abs(vel).max())
    np.testing.assert_allclose((vp - vm) / (2 * h), acc, rtol=1e-5, atol=1e-5 * np.abs(acc).max())


def test_jerk_and_snap_are_continuous_at_interior_knots():
    t, p, sp = _random_spline()
    h = 1e-7
    ev = lambda x: np.asarray(spline.evaluate(sp, jnp.asarray(x))[2])
    for k in range(1, len(t) - 1):
        # one-sided differences of the acceleration on each side of the knot
        left = (ev([t[k] - h]) - ev([t[k] - 2 * h])) / h
        right = (ev([t[k] + 2 * h]) - ev([t[k] + h])) / h
        scale = np.abs(left).max() + 1.0
        np.testing.assert_allclose(left, right, atol=1e-3 * scale)


def _jerk_cost(times, points, vel, acc):
    s = spline.MinJerkSpline(jnp.asarray(times), jnp.asarray(points), jnp.asarray(vel), jnp.asarray(acc))
    tq = np.linspace(times[0], times[-1], 20001)
    h = 1e-5
    a = lambda x: np.asarray(spline.evaluate(s, jnp.asarray(x))[2])
    jerk = (a(np.clip(tq + h, times[0], times[-1])) - a(np.clip(tq - h, times[0], times[-1]))) / (2 * h)
    return float(np.sum(jerk**2) * (tq[1] - tq[0]))


def test_minimises_integrated_squared_jerk():
    """Any other C2 quintic through the same points with the same end conditions jerks more."""
    t, p, sp = _random_spline(n=6, d=2, seed=1)
    best = _jerk_cost(t, p, sp.vel, sp.acc)
    rng = np.random.default_rng(2)
    for _ in range(5):
        dv = rng.normal(size=sp.vel.shape) * 0.3
        da = rng.normal(size=sp.acc.shape) * 10.0
        dv[[0, -1]] = 0.0
        da[[0, -1]] = 0.0
        assert _jerk_cost(t, p, np.asarray(sp.vel) + dv, np.asarray(sp.acc) + da) > best


def test_two_points_give_the_classic_profile():
    sp = spline.fit_min_jerk(jnp.asarray([0.0, 2.0]), jnp.asarray([[1.0], [3.0]]))
    s = np.linspace(0, 1, 11)
    pos, vel, _ = spline.evaluate(sp, jnp.asarray(2.0 * s))
    np.testing.assert_allclose(np.asarray(pos)[:, 0], 1.0 + 2.0 * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=1e-12)
    np.testing.assert_allclose(np.asarray(vel)[:, 0], (30 * s**2 - 60 * s**3 + 30 * s**4), atol=1e-12)


def test_resample_25_to_100_hz_and_gradients():
    rng = np.random.default_rng(3)
    frames = jnp.asarray(rng.normal(size=(122, 4)))
    t, pos, vel, acc = spline.resample(frames, fps=25.0, dt=0.01)
    assert t.shape == (485,) and pos.shape == (485, 4)
    np.testing.assert_allclose(np.asarray(pos)[::4], np.asarray(frames), atol=1e-10)
    assert spline.num_samples(122, 25.0, 0.01) == 485
    assert spline.num_samples(100, 30.0, 0.01) == 331
    # differentiable in the via points: the spline is linear in them
    loss = lambda f: jnp.sum(spline.resample(f, 25.0, 0.01)[3] ** 2)
    g = jax.grad(loss)(frames)
    e = np.zeros(frames.shape)
    e[40, 2] = 1e-6
    fd = (loss(frames + e) - loss(frames - e)) / 2e-6
    assert float(g[40, 2]) == pytest.approx(float(fd), rel=1e-5)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="at least 2"):
        spline.fit_min_jerk(jnp.zeros(1), jnp.zeros((1, 3)))
    with pytest.raises(ValueError, match="times"):
        spline.fit_min_jerk(jnp.zeros(3), jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="num_frames"):
        spline.num_samples(1, 25.0, 0.01)
