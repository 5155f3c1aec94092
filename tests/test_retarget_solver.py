"""Batched LM retargeting: round trips under vmap, limits, couplings, temporal term, masks."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from retarget import synthetic
from retarget.config import SolverConfig, default_config
from retarget.pipeline import retarget_batch, retarget_sequence
from retarget.problem import build_problem
from retarget.robots import ADROIT, gymnasium_adroit_model
from retarget.solver import lm_minimize, solve_batch

B, T = 8, 40  # one compiled solver per problem kind for the whole module


@pytest.fixture(scope="module")
def model():
    return gymnasium_adroit_model()


def _cfg(alpha):
    return dataclasses.replace(default_config(), alpha=alpha)


def _perturbed_start(problem, z, key, scale=0.1):
    z0 = z[:, 0] + scale * jax.random.normal(key, z[:, 0].shape)
    return jnp.clip(z0, problem.space.lower, problem.space.upper)


def _check_inside(problem, z):
    lo, hi = np.asarray(problem.space.lower), np.asarray(problem.space.upper)
    z = np.asarray(z)
    assert np.all(z >= lo - 1e-6) and np.all(z <= hi + 1e-6)
    q = np.asarray(problem.space.to_q(jnp.asarray(z)))
    qlo, qhi = np.asarray(problem.space.q_lower), np.asarray(problem.space.q_upper)
    assert np.all(q >= qlo - 1e-5) and np.all(q <= qhi + 1e-5)
    # distal joints follow the middle ones exactly (the fixed tendons T_*J1c)
    for f, l, ratio in problem.space.followers:
        np.testing.assert_allclose(q[..., f], ratio * q[..., l], atol=1e-5)


@pytest.mark.parametrize("use_wrist", [False, True], ids=["hand_only", "wrist"])
def test_round_trip_under_vmap(model, use_wrist):
    """Random smooth q inside the limits -> robot TSVs -> solve from a perturbed start."""
    cfg = _cfg(0.0)
    problem = build_problem(model, cfg, use_wrist=use_wrist)
    z = synthetic.random_smooth_z(problem, jax.random.PRNGKey(1), B, T)
    targets = synthetic.robot_targets(problem, z)
    z0 = _perturbed_start(problem, z, jax.random.PRNGKey(2))
    zs, info = solve_batch(problem, targets, z0, jnp.ones((B, T)), cfg.solver)
    assert zs.shape == (B, T, len(problem.space.free))
    assert float(info.tsv_max.max()) < 1e-3, "TSV error above 1 mm"
    assert float(info.tsv_error.mean()) < 1e-4
    _check_inside(problem, zs)
    assert np.all(np.asarray(info.iterations) <= cfg.solver.first_frame_iters)
    assert np.all(np.asarray(info.iterations)[:, 1:] <= cfg.solver.max_iters)
    assert float(np.mean(info.converged)) > 0.95
    if use_wrist:
        assert float(info.wrist_pos_error.max()) < 1e-3
        assert float(info.wrist_rot_error.max()) < 1e-2
    else:
        # the arm is held at fixed_arm_qpos
        q = np.asarray(problem.space.to_q(zs))
        np.testing.assert_allclose(q[..., :6], np.broadcast_to(cfg.fixed_arm_qpos, q[..., :6].shape), atol=1e-6)


def test_limits_hold_on_unreachable_targets(model):
    """Targets far outside the workspace: the solution stays inside every limit and reports hits."""
    cfg = _cfg(0.0)
    problem = build_problem(model, cfg, use_wrist=False)
    z = synthetic.random_smooth_z(problem, jax.random.PRNGKey(3), B, T)
    targets = synthetic.robot_targets(problem, z)
    targets = targets.replace(vectors=targets.vectors * 3.0)  # fingers three times too long
    zs, info = solve_batch(problem, targets, z[:, 0], jnp.ones((B, T)), cfg.solver)
    _check_inside(problem, zs)
    assert np.all(np.isfinite(np.asarray(zs)))
    assert float(np.mean(info.limit_hits)) > 1.0
    assert float(info.tsv_error.mean()) > 0.01


def _jerk(q):
    return float(np.mean(np.abs(np.diff(np.asarray(q), n=3, axis=1))))


def test_temporal_term_reduces_jerk(model):
    problem0 = build_problem(model, _cfg(0.0), use_wrist=False)
    z = synthetic.random_smooth_z(problem0, jax.random.PRNGKey(4), B, T)
    targets = synthetic.robot_targets(problem0, z)
    noise = 0.005 * jax.random.normal(jax.random.PRNGKey(5), targets.vectors.shape)
    noisy = targets.replace(vectors=targets.vectors + noise)
    mask = jnp.ones((B, T))
    jerks, errors = {}, {}
    for alpha in (0.0, 8e-3):
        problem = build_problem(model, _cfg(alpha), use_wrist=False)
        zs, info = solve_batch(problem, noisy, z[:, 0], mask, default_config().solver)
        jerks[alpha] = _jerk(problem.space.to_q(zs))
        errors[alpha] = float(np.mean(info.tsv_error))
        if alpha:
            # a per-frame factor of 1 everywhere is the default; 0 on the second half leaves
            # the first half as it was
            weight = np.ones((B, T), np.float32)
            z1, _ = solve_batch(problem, noisy, z[:, 0], mask, default_config().solver, jnp.asarray(weight))
            np.testing.assert_allclose(np.asarray(z1), np.asarray(zs), atol=1e-6)
            weight[:, T // 2:] = 0.0
            z_half, _ = solve_batch(problem, noisy, z[:, 0], mask, default_config().solver, jnp.asarray(weight))
            np.testing.assert_allclose(np.asarray(z_half)[:, :T // 2], np.asarray(zs)[:, :T // 2], atol=1e-6)
        else:
            z_free = np.asarray(zs)
    assert jerks[8e-3] < 0.8 * jerks[0.0], jerks
    # the smoother solution fits the noisy targets a little worse, not much worse
    assert errors[0.0] <= errors[8e-3] < errors[0.0] + 5e-3, errors
    # without the term the second half follows the noise as alpha = 0's solution does
    half = problem.space.to_q(jnp.asarray(z_half))[:, T // 2:]
    assert _jerk(half) > 0.9 * _jerk(problem.space.to_q(jnp.asarray(z_free))[:, T // 2:]), "weight 0 kept the term"


def test_masked_frames_hold_the_last_solution(model):
    cfg = _cfg(0.0)
    problem = build_problem(model, cfg, use_wrist=False)
    z = synthetic.random_smooth_z(problem, jax.random.PRNGKey(6), B, T)
    targets = synthetic.robot_targets(problem, z)
    mask = np.ones((B, T), np.float32)
    mask[:, 10:15] = 0.0
    mask[0, :5] = 0.0  # a sequence that starts late
    # garbage on the masked frames must not leak into the solution
    vectors = np.asarray(targets.vectors).copy()
    vectors[mask == 0] = 1e3
    targets = targets.replace(vectors=jnp.asarray(vectors))
    zs, info = solve_batch(problem, targets, z[:, 0], jnp.asarray(mask), cfg.solver)
    zs = np.asarray(zs)
    for t in range(10, 15):
        np.testing.assert_array_equal(zs[:, t], zs[:, 9])
    assert np.all(np.asarray(info.iterations)[mask == 0] == 0)
    np.testing.assert_array_equal(np.asarray(info.valid), mask > 0)
    assert float(np.asarray(info.tsv_max)[mask > 0].max()) < 1e-3


def test_lm_minimize_box_constrained_quadratic():
    """min 0.5 |A z - b|^2 on a box: the answer is known in closed form when A is diagonal."""
    a = jnp.asarray([1.0, 2.0, 0.5, 3.0])
    b = jnp.asarray([2.0, -4.0, 0.1, 0.3])
    lower = jnp.asarray([-1.0, -1.0, -1.0, 0.2])
    upper = jnp.asarray([1.0, 1.0, 1.0, 0.2])  # the last variable is held

    def fun(z):
        r = a * z - b
        return 0.5 * jnp.sum(r * r), a * r, jnp.diag(a * a), {}

    tight = SolverConfig(ftol=1e-10, ftol_abs=0.0)
    z, info = jax.jit(lambda z0: lm_minimize(fun, z0, lower, upper, 50, tight))(jnp.zeros(4))
    expected = np.clip(np.asarray(b / a), np.asarray(lower), np.asarray(upper))
    # bound variables exactly at their bounds; the free one to float32 resolution of f (~2.5)
    np.testing.assert_array_equal(np.asarray(z)[[0, 1, 3]], expected[[0, 1, 3]])
    np.testing.assert_allclose(np.asarray(z)[2], expected[2], atol=1e-3)
    assert bool(info.converged) and int(info.iterations) < 50


def test_pipeline_round_trip_from_keypoints(model):
    """Robot links as 'human' keypoints (shrunk by the scaling) -> retarget_batch recovers them."""
    cfg = _cfg(0.0)
    problem = build_problem(model, cfg, use_wrist=True)
    z = synthetic.random_smooth_z(problem, jax.random.PRNGKey(7), B, T)
    q_true = problem.space.to_q(z)
    kp = synthetic.robot_keypoints(model, ADROIT, q_true, cfg.scaling)
    q, info = retarget_batch(model, kp, has_wrist=True, config=cfg)
    assert q.shape == (B, T, 30)
    # the arm + wrist are redundant for the palm pose; with a wrist joint at its limit a few frames
    # can sit in a local minimum (a few mm) before the motion frees them
    err = np.asarray(info.tsv_max)
    assert float(np.mean(info.tsv_error)) < 1e-4 and np.quantile(err, 0.98) < 1e-3 and err.max() < 5e-3
    assert float(np.quantile(np.asarray(info.wrist_pos_error), 0.98)) < 1e-3
    # finger joints are determined by the TSVs (the thumb and the arm/wrist split are redundant)
    fingers = [ADROIT.joints.index(n) for n in ADROIT.joints if n[:2] in ("FF", "MF", "RF") and n[2:] != "J3"]
    np.testing.assert_allclose(np.asarray(q)[..., fingers], np.asarray(q_true)[..., fingers], atol=2e-2)
    # one sequence through the convenience wrapper gives the same answer (up to float32 reduction
    # order, which moves the solution along directions the TSVs hardly see, e.g. abduction)
    q1, info1 = retarget_sequence(model, kp[0], has_wrist=True, config=cfg)
    assert q1.shape == (T, 30) and info1.tsv_error.shape == (T,)
    np.testing.assert_allclose(np.asarray(q1), np.asarray(q[0]), atol=1e-2)
    np.testing.assert_allclose(np.asarray(info1.tsv_error), np.asarray(info.tsv_error[0]), atol=1e-4)


def test_bad_input_raises(model):
    kp = np.zeros((2, 5, 21, 3), np.float32)
    with pytest.raises(ValueError, match=r"\[B, T, 21, 3\]"):
        retarget_batch(model, kp[..., :2], has_wrist=False)
    bad = kp.copy()
    bad[1, 3, 4] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        retarget_batch(model, bad, has_wrist=False)
    with pytest.raises(ValueError, match="no valid frame"):
        retarget_batch(model, kp, has_wrist=False, mask=np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"temporal_weight .* \[B, T\] = \(2, 5\)"):
        retarget_batch(model, kp, has_wrist=False, temporal_weight=np.ones((2, 4)))
    with pytest.raises(ValueError, match="temporal_weight must be finite, >= 0"):
        retarget_batch(model, kp, has_wrist=False, temporal_weight=-np.ones((2, 5)))
    with pytest.raises(ValueError, match="unknown objective"):
        build_problem(model, dataclasses.replace(default_config(), objective="nope"), use_wrist=False)
    with pytest.raises(ValueError, match="fixed_arm_qpos"):
        build_problem(model, dataclasses.replace(default_config(), fixed_arm_qpos=(0.0,)), use_wrist=False)


@pytest.mark.parametrize("objective", ["fingertip", "position"])
def test_other_objectives_round_trip(model, objective):
    # 5 fingertip vectors leave much of the hand free: a tiny temporal weight keeps that null
    # space from drifting into the limits (with alpha = 0 one sequence in 8 sticks at a limit)
    alpha = 1e-4 if objective == "fingertip" else 0.0
    cfg = dataclasses.replace(default_config(), alpha=alpha, objective=objective)
    problem = build_problem(model, cfg, use_wrist=False)
    assert problem.objective.num_vectors == (5 if objective == "fingertip" else 6)
    assert float(problem.scaling) == pytest.approx(cfg.scaling if objective == "fingertip" else 1.0)
    z = synthetic.random_smooth_z(problem, jax.random.PRNGKey(8), B, T)
    targets = synthetic.robot_targets(problem, z)
    zs, info = solve_batch(problem, targets, _perturbed_start(problem, z, jax.random.PRNGKey(9)), jnp.ones((B, T)), cfg.solver)
    assert float(info.tsv_max.max()) < (2e-3 if alpha else 1e-3)
    assert float(info.tsv_error.mean()) < 2e-4
    _check_inside(problem, zs)


def test_config_overrides_use_the_project_syntax():
    from dexmv_jax.config import ConfigError, apply_overrides

    cfg = apply_overrides(default_config(), ["alpha=0", "solver.max_iters=20", "objective=position", "actions.force_terms=dexmv"])
    assert (cfg.alpha, cfg.solver.max_iters, cfg.objective, cfg.actions.force_terms) == (0.0, 20, "position", "dexmv")
    hash(cfg)  # static argument of the jitted solver
    with pytest.raises(ConfigError, match="valid keys"):
        apply_overrides(default_config(), ["solver.nope=1"])
    with pytest.raises(ConfigError, match="not one of"):
        apply_overrides(default_config(), ["objective=tips"])
    with pytest.raises(ValueError, match=">= 0"):
        apply_overrides(default_config(), ["alpha=-1"])
