"""End-to-end trainer tests on the point-mass toy env: each trainer learns, DAPG with good
demos beats TRPO on the same samples, vmapped seeds and swept scalars behave, metrics stream
while the program runs, and chunked checkpointed runs equal uninterrupted ones.

One compiled program per trainer (module-scoped fixtures, seeds vmapped) keeps the compile
count low. Reference numbers on this env: random policy return about -3, expert about 31.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import algos
from algos import checkpoint
from dexmv_jax.config import apply_overrides
from envs import toy

pytestmark = pytest.mark.slow

NUM_ITERS = 30
EVAL_EVERY = 10
SEEDS = 4  # distinct seeds per trainer


@pytest.fixture(scope="module")
def env():
    return toy.make("toy-pointmass")


@pytest.fixture(scope="module")
def demos(env):
    d, success = toy.expert_demos(env, jax.random.key(123), 20)
    assert float(jnp.mean(success)) == 1.0  # the scripted expert is good
    return d


def _config(algo, *extra):
    base = [f"num_iters={NUM_ITERS}", f"eval_every={EVAL_EVERY}", "eval_episodes=50"]
    if algo != "bc":
        base.append("num_traj=16")
    return apply_overrides(algos.default_config(algo), base + list(extra))


def _keys():
    return jax.random.split(jax.random.key(0), SEEDS)


def _run(cfg, env, demos, keys, hparams=None, callback=None):
    train = algos.make_train(cfg, env, demos, callback=callback)
    if hparams is None:
        state, metrics = jax.jit(jax.vmap(train))(keys)
    else:
        state, metrics = jax.jit(jax.vmap(train))(keys, hparams)
    return state, jax.tree.map(np.asarray, metrics)


@pytest.fixture(scope="module")
def trpo_run(env):
    """TRPO on SEEDS distinct seeds, then seed 0 again, then seed 0 with a smaller max KL."""
    keys = _keys()
    keys = jnp.concatenate([keys, keys[:1], keys[:1]])
    max_kl = jnp.array([0.01] * (SEEDS + 1) + [0.002])
    calls, stamps = [], []

    def callback(m):
        calls.append(m)
        stamps.append(time.perf_counter())

    state, metrics = _run(_config("trpo"), env, None, keys, {"trpo.max_kl": max_kl}, callback=callback)
    return state, metrics, (calls, stamps, time.perf_counter())


@pytest.fixture(scope="module")
def dapg_run(env, demos):
    return _run(_config("dapg"), env, demos, _keys())


def _final_eval(metrics, n=SEEDS):
    ev = metrics["eval"]
    return ev["eval/return"][:n, -1].mean(), ev["eval/success"][:n, -1].mean()


def test_trpo_learns(trpo_run):
    _, metrics, _ = trpo_run
    ret, success = _final_eval(metrics)
    assert ret > 12.0 and success > 0.5, (ret, success)
    kl = metrics["train"]["trpo/kl"][:SEEDS]
    assert np.all(kl <= 1.5 * 0.01 + 1e-6)
    assert np.mean(kl > 0) > 0.9  # nearly every step is accepted


def test_vmapped_seeds_identical_and_different(trpo_run):
    state, metrics, _ = trpo_run
    tr = metrics["train"]["train/return"]
    np.testing.assert_array_equal(tr[0], tr[SEEDS])  # same seed, same result
    same = jax.tree.map(lambda x: np.asarray(x[0] == x[SEEDS]).all(), state.policy)
    assert all(jax.tree.leaves(same))
    assert not np.allclose(tr[0], tr[1])  # different seeds differ
    assert len({float(np.sum(tr[i])) for i in range(SEEDS)}) == SEEDS


def test_swept_max_kl_is_applied_per_element(trpo_run):
    _, metrics, _ = trpo_run
    kl = metrics["train"]["trpo/kl"]
    assert np.all(kl[-1] <= 1.5 * 0.002 + 1e-6)
    assert kl[-1].mean() < 0.4 * kl[0].mean()
    assert not np.allclose(metrics["train"]["train/return"][-1], metrics["train"]["train/return"][0])


def test_metrics_stream_batched_to_the_callback(trpo_run):
    _, metrics, (calls, stamps, returned) = trpo_run
    # Streamed while the program runs, not delivered together when it returns.
    assert stamps[-1] - stamps[0] > 0.3 * (returned - stamps[0])
    train_calls = [c for c in calls if "train/return" in c]
    eval_calls = [c for c in calls if "eval/return" in c]
    assert len(train_calls) == NUM_ITERS and len(eval_calls) == NUM_ITERS // EVAL_EVERY
    # One call per iteration carrying every vmapped element, in iteration order.
    assert all(c["train/return"].shape == (SEEDS + 2,) for c in calls if "train/return" in c)
    assert [int(c["iteration"][0]) for c in train_calls] == list(range(NUM_ITERS))
    np.testing.assert_allclose(
        np.stack([c["train/return"] for c in train_calls], axis=1), metrics["train"]["train/return"]
    )
    assert [int(c["iteration"][0]) for c in eval_calls] == [9, 19, 29]


def test_dapg_learns_and_beats_trpo_at_equal_samples(trpo_run, dapg_run):
    _, trpo_m, _ = trpo_run
    _, dapg_m = dapg_run
    ret, success = _final_eval(dapg_m)
    assert ret > 20.0 and success > 0.8, (ret, success)
    # Same seeds, same number of env steps: compare the whole learning curve and the end.
    dapg_auc = dapg_m["train"]["train/return"][:SEEDS].mean()
    trpo_auc = trpo_m["train"]["train/return"][:SEEDS].mean()
    assert dapg_auc > trpo_auc + 2.0, (dapg_auc, trpo_auc)
    assert ret > _final_eval(trpo_m)[0] + 3.0
    assert np.all(np.diff(dapg_m["train"]["dapg/demo_weight"][0]) < 0)  # lambda1^k decays


def test_soil_learns(env, demos):
    cfg = _config("soil", "soil.steps=100", "soil.buffer_size=5000")
    _, metrics = _run(cfg, env, demos, _keys())
    ret, success = _final_eval(metrics)
    assert ret > 12.0 and success > 0.5, (ret, success)
    loss = metrics["train"]["soil/inverse_loss"]
    assert loss[:, -1].mean() < loss[:, 0].mean()  # the inverse model improves


def test_gail_learns(env, demos):
    _, metrics = _run(_config("gail"), env, demos, _keys())
    ret, success = _final_eval(metrics)
    assert ret > 15.0 and success > 0.6, (ret, success)
    assert np.all((metrics["train"]["gail/score_mean"] > 0) & (metrics["train"]["gail/score_mean"] < 1))


@pytest.mark.parametrize("normalize", [False, True])
def test_bc_learns(env, demos, normalize):
    cfg = apply_overrides(_config("bc"), ["num_iters=20", f"bc.normalize={str(normalize).lower()}"])
    _, metrics = _run(cfg, env, demos, _keys())
    ret, success = _final_eval(metrics)
    assert ret > 25.0 and success > 0.9, (ret, success)
    loss = metrics["train"]["bc/loss"]
    assert np.all(loss[:, -1] < 0.2 * loss[:, 0])


def test_trainers_refuse_wrong_demos(env, demos):
    with pytest.raises(ValueError, match="needs demos"):
        algos.make_train(_config("dapg"), env, None)
    with pytest.raises(ValueError, match="rewards only"):
        algos.make_train(_config("trpo"), env, demos)
    bad = dict(demos, observations=demos["observations"][..., :4])
    with pytest.raises(ValueError, match="obs/action sizes 4/2 but the env has 6/2"):
        algos.make_train(_config("gail"), env, bad)
    with pytest.raises(ValueError, match="unknown hparams"):
        algos.make_train_fns(_config("trpo"), env).init(jax.random.key(0), {"trpo.max_kll": 0.1})


def test_chunked_checkpointed_run_equals_uninterrupted(env, demos, tmp_path):
    # SOIL carries the most state (inverse model, its Adam state, a ring buffer that wraps).
    cfg = _config("soil", "num_iters=4", "eval_every=2", "num_traj=4", "soil.steps=20", "soil.buffer_size=300")
    fns = algos.make_train_fns(cfg, env, demos)
    keys = jax.random.split(jax.random.key(7), 2)
    path = tmp_path / "run.npz"
    # A run "killed" after its first chunk, then restarted with the same arguments.
    state_a, hist_a = algos.train_resumable(cfg, fns, keys, path, chunk_iters=2, num_iters=2, batched=True)
    assert checkpoint.read_metadata(path)["iteration"].tolist() == [2, 2] and len(hist_a) == 1
    state_b, hist_b = algos.train_resumable(cfg, fns, keys, path, chunk_iters=2, batched=True)
    assert len(hist_b) == 1  # only the missing chunk ran
    # The same program split differently: init, then 4 iterations in one chunk. (A program
    # that also fuses init may differ in the last float bits, which training amplifies.)
    init = jax.jit(jax.vmap(fns.init))
    full_state, full_m = jax.jit(jax.vmap(fns.run, in_axes=(0, None)), static_argnums=1)(init(keys), 4)
    for a, b in zip(jax.tree.leaves(state_b), jax.tree.leaves(full_state)):
        if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
            a, b = jax.random.key_data(a), jax.random.key_data(b)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    chunked = np.concatenate([hist_a[0]["train"]["train/return"], hist_b[0]["train"]["train/return"]], axis=1)
    np.testing.assert_array_equal(chunked, np.asarray(full_m["train"]["train/return"]))
    assert int(state_b.aux.buffer.size[0]) == 300  # 4 iterations x 4 x 50 transitions wrapped
    other = apply_overrides(cfg, ["soil.steps=21"])
    with pytest.raises(ValueError, match=r"another config \(soil.steps: 20 in the checkpoint, 21 now\)"):
        algos.train_resumable(other, algos.make_train_fns(other, env, demos), keys, path, chunk_iters=2, batched=True)
    algos.check_resumable(apply_overrides(cfg, ["num_iters=9"]), path)  # num_iters alone may differ
    # a finished run is extended with a larger num_iters (the only key that may differ)
    longer = apply_overrides(cfg, ["num_iters=6"])
    state_c, hist_c = algos.train_resumable(longer, fns, keys, path, chunk_iters=2, batched=True)
    assert len(hist_c) == 1 and checkpoint.read_metadata(path)["iteration"].tolist() == [6, 6]
    assert np.asarray(state_c.iteration).tolist() == [6, 6]
