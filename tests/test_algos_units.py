"""Unit tests of the trainers' pieces against hand computations and exact references."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import algos
from algos import bc, checkpoint, common, demos as demos_lib, networks, soil, trpo
from algos.config import validate
from algos.dapg import dapg_term
from dexmv_jax.config import ConfigError, apply_overrides


# ----------------------------------------------------------------------------- GAE


def test_gae_matches_hand_computation():
    rewards = jnp.array([[1.0, 2.0, 3.0], [0.0, 0.0, 1.0]])
    values = jnp.array([[0.5, 1.0, 1.5], [0.0, 0.0, 0.0]])
    last = jnp.array([2.0, 10.0])
    adv, ret = common.gae(rewards, values, last, gamma=0.9, lam=0.8)
    # Row 0 by hand: deltas 1 + .9*1 - .5 = 1.4, 2 + .9*1.5 - 1 = 2.35, 3 + .9*2 - 1.5 = 3.3;
    # A2 = 3.3, A1 = 2.35 + .72*3.3 = 4.726, A0 = 1.4 + .72*4.726 = 4.80272.
    # Returns bootstrap with V(s_T) = 2: R2 = 4.8, R1 = 2 + .9*4.8 = 6.32, R0 = 6.688.
    np.testing.assert_allclose(adv[0], [4.80272, 4.726, 3.3], rtol=1e-5)
    np.testing.assert_allclose(ret[0], [6.688, 6.32, 4.8], rtol=1e-5)
    # Row 1: deltas 0, 0, 1 + .9*10 = 10; A = (.72^2*10, .72*10, 10); R = (8.1, 9, 10).
    np.testing.assert_allclose(adv[1], [5.184, 7.2, 10.0], rtol=1e-5)
    np.testing.assert_allclose(ret[1], [8.1, 9.0, 10.0], rtol=1e-5)


def test_gae_with_lambda_one_is_return_minus_value():
    key = jax.random.key(3)
    r, v, last = jax.random.normal(key, (4, 7)), jax.random.normal(key, (4, 7)) * 2, jnp.arange(4.0)
    adv, ret = common.gae(r, v, last, gamma=0.97, lam=1.0)
    np.testing.assert_allclose(adv, ret - v, atol=1e-5)


def test_whiten():
    x = jnp.array([1.0, 2.0, 3.0, 10.0])
    w = common.whiten(x)
    assert abs(float(jnp.mean(w))) < 1e-6 and abs(float(jnp.std(w)) - 1.0) < 1e-5


def test_epoch_indices_cover_every_sample_each_epoch():
    idx = np.asarray(common.epoch_indices(jax.random.key(0), n=10, batch_size=4, epochs=2))
    assert idx.shape == (6, 4)  # ceil(10 / 4) = 3 minibatches per epoch
    for epoch in idx.reshape(2, -1):
        assert set(epoch.tolist()) == set(range(10))


# ----------------------------------------------------------------------------- CG, FVP, TRPO


def test_conjugate_gradient_solves_spd_system():
    key = jax.random.key(0)
    m = jax.random.normal(key, (12, 12))
    a = m @ m.T + 0.5 * jnp.eye(12)
    b = jax.random.normal(jax.random.key(1), (12,))
    x, info = trpo.conjugate_gradient(lambda v: a @ v, b, iters=40, tol=1e-10)
    np.testing.assert_allclose(x, jnp.linalg.solve(a, b), rtol=2e-3, atol=2e-3)
    assert bool(info.converged) and int(info.iterations) <= 40
    # Ten iterations on a 12-d system: a partial solve, but the residual must have dropped.
    _, info10 = trpo.conjugate_gradient(lambda v: a @ v, b, iters=10)
    assert float(info10.residual) < 0.5 * float(jnp.linalg.norm(b))


def _small_policy(key, obs=3, act=2):
    params = networks.policy_init(key, obs, act, (5,), 0.0, 1.0)
    return dict(params, log_std=jnp.array([-0.3, 0.4])[:act])


def test_fisher_vector_product_equals_kl_hessian():
    key = jax.random.key(0)
    params = _small_policy(key)
    obs = jax.random.normal(jax.random.key(1), (6, 3))
    flat, unravel = ravel_pytree(params)
    mean0, log_std0 = networks.policy_apply(params, obs)

    def kl(f):
        mean, log_std = networks.policy_apply(unravel(f), obs)
        return jnp.mean(networks.gaussian_kl(mean0, log_std0, mean, log_std))

    hessian = jax.hessian(kl)(flat)
    for i in range(3):
        v = jax.random.normal(jax.random.key(10 + i), flat.shape)
        fv = ravel_pytree(trpo.fisher_vector_product(networks.policy_apply, params, obs, unravel(v)))[0]
        np.testing.assert_allclose(fv, hessian @ v, rtol=1e-4, atol=1e-5)
        damped = trpo.fisher_vector_product(networks.policy_apply, params, obs, unravel(v), 0.1)
        np.testing.assert_allclose(ravel_pytree(damped)[0], hessian @ v + 0.1 * v, rtol=1e-4, atol=1e-5)


def _random_batch(params, n=256, obs_size=3, seed=0):
    k1, k2, k3 = jax.random.split(jax.random.key(seed), 3)
    obs = jax.random.normal(k1, (n, obs_size))
    mean, log_std = networks.policy_apply(params, obs)
    actions = networks.gaussian_sample(mean, log_std, k2)
    # Advantages that favour actions above the mean in the first dimension: a learnable signal.
    adv = common.whiten(actions[:, 0] - mean[:, 0] + 0.3 * jax.random.normal(k3, (n,)))
    return trpo.make_policy_batch(networks.policy_apply, params, obs, actions, adv / n, n)


@pytest.mark.parametrize("max_kl", [0.01, 0.05])
def test_trpo_step_respects_kl_and_improves_surrogate(max_kl):
    params = _small_policy(jax.random.key(2))
    batch = _random_batch(params)
    ng = trpo.natural_gradient(networks.policy_apply)
    new, state, info = jax.jit(ng.update)(params, ng.init(params), batch, max_kl, 1e-4)
    kl = float(trpo.mean_kl(networks.policy_apply, new, batch))
    assert float(info.step_fraction) > 0 and int(state.count) == 1
    assert 0.2 * max_kl < kl <= 1.5 * max_kl
    assert np.isclose(kl, float(info.kl), rtol=1e-4)
    gain = float(trpo.surrogate(networks.policy_apply, new, batch) - jnp.sum(batch.weights))
    assert gain > 0 and np.isclose(gain, float(info.gain), rtol=1e-3)


def test_trpo_step_is_zero_without_signal():
    params = _small_policy(jax.random.key(2))
    batch = _random_batch(params).replace(weights=jnp.zeros(256))
    ng = trpo.natural_gradient(networks.policy_apply)
    new, _, info = jax.jit(ng.update)(params, ng.init(params), batch)
    np.testing.assert_array_equal(ravel_pytree(new)[0], ravel_pytree(params)[0])
    assert float(info.step_fraction) == 0.0


def _normalised_step(cg_iters):
    """One TRPO step of a linear policy on inputs of scales 1, 0.1 and 10, in raw and in
    normalised coordinates -> the new policy's means on the samples, by coordinates."""
    scales = jnp.asarray([1.0, 0.1, 10.0])
    params = networks.policy_init(jax.random.key(2), 3, 2, (), 0.0, 1.0)
    batch = _random_batch(params)
    obs = batch.obs * scales
    params = networks.fold_normalization(params, jnp.zeros(3), scales, jnp.zeros(2), jnp.ones(2))
    batch = trpo.make_policy_batch(networks.policy_apply, params, obs, batch.actions, batch.weights, 256)
    steps = {}
    for name, norm in (("raw", None), ("normalised", bc.demo_normalization(obs, batch.actions))):
        apply = networks.normalized_policy_apply(norm)
        start = bc.unfold(params, norm)
        np.testing.assert_allclose(apply(start, obs)[0], networks.policy_apply(params, obs)[0], atol=1e-9)
        ng = trpo.natural_gradient(apply, cg_iters=cg_iters, cg_tol=1e-30)
        new, _, info = ng.update(start, ng.init(start), batch, 1e-4, 1e-10)
        assert float(info.step_fraction) == 1.0
        steps[name] = networks.policy_apply(bc.fold(new, norm), obs)[0]
    return steps


def test_step_in_normalised_coordinates_is_the_natural_gradient_step():
    """The exact natural gradient does not depend on the coordinates; truncated CG does."""
    with jax.enable_x64(True):
        exact = _normalised_step(cg_iters=50)  # 10 parameters: CG is exact
        np.testing.assert_allclose(exact["normalised"], exact["raw"], rtol=1e-6, atol=1e-9)
        truncated = _normalised_step(cg_iters=2)
        raw_err = float(jnp.max(jnp.abs(truncated["raw"] - exact["raw"])))
        norm_err = float(jnp.max(jnp.abs(truncated["normalised"] - exact["raw"])))
        assert norm_err < 0.5 * raw_err, (norm_err, raw_err)


@pytest.mark.parametrize("key", ["trpo.normalize", "value.normalize"])
def test_normalised_steps_need_demos(key):
    cfg = apply_overrides(algos.default_config("trpo"), [f"{key}=true"])
    with pytest.raises(ValueError, match=f"{key}=true .* trpo uses no demos; use it with dapg, soil or gail"):
        validate(cfg)
    validate(apply_overrides(algos.default_config("dapg"), [f"{key}=true"]))


def test_standardised_value_inputs_fit_a_return_carried_by_a_small_input():
    """The return depends on a 0.01-scale input (as relocate's on its target vectors): with
    ``value.normalize`` the baseline's 2 epochs of the trainer's fit explain most of it, read
    raw (mjrl's clip/10) they explain little of it."""
    rng = np.random.default_rng(0)
    n = 4096
    obs = np.concatenate([rng.normal(0, 0.5, (n, 4)), rng.normal(0, 0.01, (n, 2))], 1).astype(np.float32)
    returns = jnp.asarray((obs[:, 4] - obs[:, 5]) / 0.01, jnp.float32)  # std ~1.4
    vcfg = algos.default_config("dapg").value
    norm = bc.obs_normalization(jnp.asarray(obs), 1)[:2]

    def explained(norm):
        feats = networks.value_features(jnp.asarray(obs), jnp.zeros(n), vcfg.obs_clip, vcfg.time_scale, norm)
        opt = common.adam(vcfg.learning_rate, vcfg.weight_decay)
        params = networks.value_init(jax.random.key(0), obs.shape[1], vcfg.hidden)
        idx = common.epoch_indices(jax.random.key(1), n, vcfg.batch_size, vcfg.epochs)
        params, _, _ = common.fit(lambda p, b: jnp.mean((networks.value_apply(p, b[0]) - b[1]) ** 2), opt,
                                  params, opt.init(params), lambda i: (feats[idx[i]], returns[idx[i]]),
                                  idx.shape[0])
        return float(common.explained_variance(networks.value_apply(params, feats), returns))

    raw, standardised = explained(None), explained(norm)
    assert standardised > 0.9 and raw < 0.5, (raw, standardised)  # measured: 0.997 and 0.0003


def test_explained_variance():
    y = jnp.array([1.0, 2.0, 3.0, 4.0])
    assert float(common.explained_variance(y, y)) == pytest.approx(1.0)
    assert float(common.explained_variance(jnp.full(4, 2.5), y)) == pytest.approx(0.0, abs=1e-6)
    # residuals [1, -1, 1, -1]: variance 1 against 1.25
    assert float(common.explained_variance(y + jnp.array([1.0, -1.0, 1.0, -1.0]), y)) == pytest.approx(0.2)


def test_dapg_term_raises_demo_log_likelihood():
    key = jax.random.key(0)
    params = networks.policy_init(key, 3, 2, (8,), 0.0, 0.01)
    demo_obs = np.asarray(jax.random.normal(jax.random.key(1), (4, 10, 3)))
    demo_act = np.tanh(demo_obs[..., :2] * 2.0)  # a deterministic expert, far from the init mean
    flat = demos_lib.flatten_demos({"observations": demo_obs, "actions": demo_act, "mask": np.ones((4, 10))})
    cfg = algos.default_config("dapg")
    term = dapg_term(cfg, flat)
    hp = {k: jnp.asarray(v) for k, v in term.hparams.items()}
    n = 64
    pol_obs = jax.random.normal(jax.random.key(2), (n, 3))
    pol_act = jax.random.normal(jax.random.key(3), (n, 2))
    # Zero policy advantages: the step direction is the demo term alone.
    _, out, metrics = term.apply((), key, None, jnp.zeros(n), jnp.asarray(3), hp)
    np.testing.assert_allclose(float(metrics["dapg/demo_weight"]), 0.1 * 0.99**3, rtol=1e-6)
    np.testing.assert_allclose(out.extra_advantages, 1e-2 * 0.1 * 0.99**3, rtol=1e-6)
    obs = jnp.concatenate([pol_obs, out.extra_obs])
    act = jnp.concatenate([pol_act, out.extra_actions])
    weights = jnp.concatenate([out.advantages, out.extra_advantages]) / n
    batch = trpo.make_policy_batch(networks.policy_apply, params, obs, act, weights, n)

    def demo_ll(p):
        mean, log_std = networks.policy_apply(p, jnp.asarray(flat.obs))
        return float(jnp.mean(networks.gaussian_log_prob(mean, log_std, jnp.asarray(flat.actions))))

    ng = trpo.natural_gradient(networks.policy_apply)
    update = jax.jit(ng.update)
    new = params
    state = ng.init(params)
    before = demo_ll(params)
    for _ in range(3):
        batch = trpo.make_policy_batch(networks.policy_apply, new, obs, act, weights, n)
        new, state, info = update(new, state, batch)
        assert float(info.step_fraction) > 0
    assert demo_ll(new) > before + 0.05


@pytest.mark.parametrize("hidden", [(8, 8), ()])
def test_folded_normalisation_equals_the_normalised_policy(hidden):
    ks = jax.random.split(jax.random.key(0), 6)
    params = networks.policy_init(ks[0], 4, 3, hidden, 0.0, 1.0)
    norm = (jax.random.normal(ks[1], (4,)), jnp.exp(jax.random.normal(ks[2], (4,))),
            jax.random.normal(ks[3], (3,)), jnp.exp(jax.random.normal(ks[4], (3,))))
    obs = jax.random.normal(ks[5], (7, 4))
    expected = networks.policy_apply(params, (obs - norm[0]) / norm[1])[0] * norm[3] + norm[2]
    folded = networks.fold_normalization(params, *norm)
    np.testing.assert_allclose(networks.policy_apply(folded, obs)[0], expected, rtol=1e-5, atol=1e-5)
    back = networks.unfold_normalization(folded, *norm)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(params)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_bc_normalisation_fits_badly_scaled_demos():
    """Inputs offset by 5 with a 0.01 spread: five epochs fit them only on normalised values."""
    obs = 5.0 + 0.01 * np.asarray(jax.random.normal(jax.random.key(1), (2000, 4)))
    act = np.tanh(100.0 * (obs[:, :2] - 5.0))
    losses = {}
    for normalize in (False, True):
        params = networks.policy_init(jax.random.key(0), 4, 2, (16, 16), 0.0, 0.01)
        cfg = dataclasses.replace(algos.default_config("bc").bc, normalize=normalize)
        fitted = bc.pretrain(jax.random.key(2), params, jnp.asarray(obs), jnp.asarray(act), cfg, -3.0)
        losses[normalize] = float(bc.bc_loss(fitted, (jnp.asarray(obs), jnp.asarray(act))))
    # The returned policy is plain (it acts on raw observations) in both cases.
    assert losses[True] < 0.05 * np.var(act) < losses[False], losses


def test_bc_log_std_offset_and_floor():
    actions = jnp.stack([0.5 * jnp.array([1.0, -1.0] * 50), 0.01 * jnp.array([1.0, -1.0] * 50)], -1)
    np.testing.assert_allclose(bc.log_std_from_demos(actions, -3.0), [np.log(0.5), -3.0], rtol=1e-5)
    np.testing.assert_allclose(bc.log_std_from_demos(actions, -3.0, -1.0), [np.log(0.5) - 1.0, -3.0], rtol=1e-5)


# ----------------------------------------------------------------------------- SOIL


def test_ring_buffer_keeps_newest_rows():
    buf = soil.ring_buffer(5, (jnp.zeros(2), jnp.zeros(())))
    buf = soil.buffer_add(buf, (jnp.ones((3, 2)), jnp.arange(3.0)))
    assert int(buf.size) == 3 and int(buf.ptr) == 3
    buf = soil.buffer_add(buf, (jnp.ones((4, 2)), 10 + jnp.arange(4.0)))
    assert int(buf.size) == 5 and int(buf.ptr) == 2
    assert sorted(np.asarray(buf.data[1]).tolist()) == [2.0, 10.0, 11.0, 12.0, 13.0]
    buf = soil.buffer_add(buf, (jnp.ones((7, 2)), 20 + jnp.arange(7.0)))  # more rows than capacity
    assert sorted(np.asarray(buf.data[1]).tolist()) == [22.0, 23.0, 24.0, 25.0, 26.0]
    idx = soil.buffer_sample_indices(soil.buffer_add(soil.ring_buffer(9, jnp.zeros(())), jnp.ones(4)), jax.random.key(0), (100,))
    assert int(idx.min()) >= 0 and int(idx.max()) <= 3


def test_inverse_model_recovers_actions_of_linear_system():
    ka, kb, ks, kact, ki, kf, kt = jax.random.split(jax.random.key(0), 7)
    a_mat = 0.9 * jnp.eye(4) + 0.05 * jax.random.normal(ka, (4, 4))
    b_mat = 0.5 * jax.random.normal(kb, (4, 2))
    n = 4000
    s = jax.random.normal(ks, (n, 4))
    a = jax.random.uniform(kact, (n, 2), minval=-1, maxval=1)
    params = soil.inverse_model_init(ki, 4, 2, (64, 64), 0.01)
    opt = common.adam(1e-3)
    buf = soil.buffer_add(soil.ring_buffer(n, (jnp.zeros(4), jnp.zeros(4), jnp.zeros(2))), (s, s @ a_mat.T + a @ b_mat.T, a))
    state = soil.SOILState(params, opt.init(params), buf)
    state, loss = jax.jit(lambda st, k: soil.fit_inverse_model(st, opt, k, 3000, 32))(state, kf)
    s_test = jax.random.normal(kt, (500, 4))
    a_test = jax.random.uniform(jax.random.key(9), (500, 2), minval=-0.9, maxval=0.9)
    pred = soil.inverse_model_apply(state.params, s_test, s_test @ a_mat.T + a_test @ b_mat.T)
    err = jnp.abs(pred - a_test)
    assert float(err.mean()) < 0.03 and float(err.max()) < 0.2, (float(err.mean()), float(err.max()))


# ----------------------------------------------------------------------------- demos


def _demo_dict(n=3, t=6, obs=4, act=2):
    rng = np.random.default_rng(0)
    return {
        "observations": rng.normal(size=(n, t, obs)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, t, act)).astype(np.float32),
        "mask": np.ones((n, t), np.float32),
    }


def test_flatten_demos_respects_mask(tmp_path):
    d = _demo_dict()
    d["mask"][1, 4:] = 0  # demo 1 has 4 valid steps
    d["observations"][1, 4:] = np.nan  # padding may hold anything
    flat = demos_lib.flatten_demos(d)
    assert flat.obs.shape == (16, 4) and flat.actions.shape == (16, 2)
    assert flat.pair_obs.shape == (5 + 3 + 5, 4)
    np.testing.assert_array_equal(flat.pair_next_obs[5], d["observations"][1, 1])
    demos_lib.save_demos(tmp_path / "d.npz", dict(d, version=1))
    loaded = demos_lib.load_demos(tmp_path / "d.npz")
    assert loaded.version == 1 and loaded.num_steps == 16 and loaded.num_demos == 3


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.pop("mask"), "lack \\['mask'\\]"),
        (lambda d: d.update(actions=d["actions"][:, :5]), "must share"),
        (lambda d: d.update(mask=d["mask"] * 2), "only 0 and 1"),
        (lambda d: d["observations"].__setitem__((2, 3, 1), np.nan), "demo 2, step 3"),
        (lambda d: d.update(observations=d["observations"][0]), "\\[N, T, obs\\]"),
    ],
)
def test_bad_demos_raise_clear_errors(change, message):
    d = _demo_dict()
    change(d)
    with pytest.raises(ValueError, match=message):
        demos_lib.as_demos(d)


def test_load_demos_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        demos_lib.load_demos(tmp_path / "none.npz")


# ----------------------------------------------------------------------------- configs


def test_default_configs_hold_the_reference_values():
    assert algos.ALGOS == ("trpo", "dapg", "soil", "gail", "bc")
    d = algos.default_config("dapg")
    assert (d.policy.hidden, d.policy.min_log_std, d.value.hidden, d.value.epochs) == ((32, 32), -3.0, (128, 128), 2)
    assert (d.trpo.gamma, d.trpo.gae_lambda, d.trpo.max_kl, d.trpo.damping, d.trpo.cg_iters) == (0.995, 0.97, 0.01, 1e-4, 10)
    assert (d.dapg.lambda0, d.dapg.lambda1, d.dapg.adv_w, d.num_traj) == (0.1, 0.99, 1e-2, 200)
    s = algos.default_config("soil").soil
    assert (s.steps, s.batch_size, s.lambda0, s.adv_w, s.buffer_size) == (500, 32, 0.01, 0.1, 1_000_000)
    g = algos.default_config("gail").gail
    assert (g.hidden, g.steps, g.batch_size) == ((64, 64), 100, 32)
    b = algos.default_config("bc")
    assert (b.num_iters, b.bc.batch_size, b.bc.learning_rate) == (5, 32, 1e-3)
    for algo in algos.ALGOS:
        cfg = algos.default_config(algo)
        assert cfg.algo == algo
        validate(cfg)


def test_overrides_go_through_the_project_syntax():
    cfg = apply_overrides(algos.default_config("soil"), ["soil.steps=50", "num_traj=8", "policy.hidden=(16,16)"])
    assert (cfg.soil.steps, cfg.num_traj, cfg.policy.hidden) == (50, 8, (16, 16))
    with pytest.raises(ConfigError, match="valid keys: .*soil.steps"):
        apply_overrides(algos.default_config("soil"), ["dapg.lambda0=1"])
    with pytest.raises(ConfigError, match="not one of"):
        apply_overrides(algos.default_config("trpo"), ["algo=dapg"])
    with pytest.raises(ValueError, match="valid algorithms"):
        algos.default_config("ppo")
    with pytest.raises(ValueError, match="multiple of eval_every"):
        validate(dataclasses.replace(algos.default_config("trpo"), num_iters=10, eval_every=3))


# ----------------------------------------------------------------------------- checkpoints


def test_checkpoint_round_trip_and_errors(tmp_path):
    cfg = algos.default_config("trpo")
    state = {
        "params": networks.policy_init(jax.random.key(0), 3, 2, (4,), 0.0, 0.01),
        "key": jax.random.split(jax.random.key(5), 2),
        "count": jnp.arange(2, dtype=jnp.int32),
    }
    path = tmp_path / "ckpt.npz"
    checkpoint.save(path, state, cfg)
    like = jax.tree.map(jnp.zeros_like, state)
    loaded = checkpoint.load(path, like)
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(loaded)):
        if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
            a, b = jax.random.key_data(a), jax.random.key_data(b)
        np.testing.assert_array_equal(a, b)
    assert checkpoint.load_config(path, algos.default_config("trpo")) == cfg
    # A state of another structure (e.g. another algorithm) is refused by name.
    with pytest.raises(ValueError, match="missing .*extra"):
        checkpoint.load(path, dict(like, extra=jnp.zeros(())))
    with pytest.raises(ValueError, match="has shape"):
        checkpoint.load(path, dict(like, count=jnp.zeros(3, jnp.int32)))
    with pytest.raises(ValueError, match="not a dexmv-jax checkpoint"):
        np.savez(tmp_path / "other.npz", a=np.zeros(2))
        checkpoint.load(tmp_path / "other.npz", like)


def test_resume_check_reads_an_option_added_later_as_its_default(tmp_path):
    """A checkpoint written before an option existed resumes under that option's default only."""
    cfg = algos.default_config("dapg")
    path = tmp_path / "ckpt.npz"
    checkpoint.save(path, {"x": jnp.zeros(2)}, cfg)
    with np.load(path) as f:
        arrays = dict(f)
    old = json.loads(str(arrays["__config__"]))
    del old["value"]["normalize"]  # as written before ``value.normalize`` was added
    arrays["__config__"] = np.asarray(json.dumps(old))
    np.savez(path, **arrays)
    algos.check_resumable(cfg, path)
    algos.check_resumable(apply_overrides(cfg, ["num_iters=7"]), path)
    with pytest.raises(ValueError, match=r"value.normalize: False in the checkpoint, True now"):
        algos.check_resumable(apply_overrides(cfg, ["value.normalize=true"]), path)
    with pytest.raises(ValueError, match=r"trpo.max_kl: 0.01 in the checkpoint, 0.02 now"):
        algos.check_resumable(apply_overrides(cfg, ["trpo.max_kl=0.02"]), path)
