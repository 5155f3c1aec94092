"""The training loop shared by all trainers, as one XLA program.

::

    train = make_train(cfg, env, demos, callback=print_progress)
    state, metrics = jax.jit(train)(key)                          # one seed
    states, metrics = jax.jit(jax.vmap(train))(keys)              # seeds vmapped

One iteration of the on-policy trainers (``trpo``, ``dapg``, ``soil``, ``gail``):

1. reset ``num_traj`` envs and roll out ``env.horizon`` steps (``lax.scan`` over a vmapped env);
2. value baseline on the visited states, GAE bootstrapped at the truncation, whitening;
3. the algorithm's term (:class:`algos.common.Term`): DAPG/SOIL append demo samples, GAIL+ adds
   the discriminator score, each updating its own auxiliary model first;
4. one natural-gradient step (:mod:`algos.trpo`), log std floored;
5. value fit on the discounted returns (after the policy update, as the reference).

``bc`` runs one epoch of behaviour cloning per iteration instead. Every ``eval_every``
iterations the mean-action policy is evaluated on ``eval_episodes`` episodes.

Iterations are a ``lax.scan`` of ``eval_every`` iterations inside a ``lax.scan`` over the
evaluation blocks, so the whole run compiles once, and ``jax.vmap`` over seeds (and over the
sweepable scalars of :data:`TrainState.hparams`) batches everything, env steps included.

Metrics come back stacked (``metrics["train"][name]`` ``[num_iters]``, ``metrics["eval"][name]``
``[num_iters // eval_every]``) and are also streamed to ``callback`` while the program runs:
one call per iteration with the training metrics and one per evaluation with the ``eval/``
metrics, each dict holding ``iteration`` and numpy values. Under ``jax.vmap`` the callback is
called once per iteration with batched values (leading axes = the vmapped axes), not once per
seed.

For runs that must survive being killed, :func:`make_train_fns` gives ``init`` and a chunked
``run(state, num_iters)``; :func:`train_resumable` saves the state after every chunk and
continues from the file.
"""

from __future__ import annotations

import json
import os
import time
import weakref
from typing import Any, Callable, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from algos import bc, checkpoint, common, networks, rollout, trpo
from algos.config import (
    BCTrainConfig,
    DAPGTrainConfig,
    GAILTrainConfig,
    SOILTrainConfig,
    TrainConfig,
    validate,
)
from algos.dapg import dapg_term
from algos.demos import Demos, FlatDemos, as_demos, flatten_demos
from algos.gail import gail_term
from algos.soil import soil_term
from dexmv_jax import config as config_lib

Callback = Callable[[dict[str, np.ndarray]], None]

TRPO_HPARAMS = ("trpo.gamma", "trpo.gae_lambda", "trpo.max_kl", "trpo.damping")


@struct.dataclass
class TrainState:
    """Everything a run carries between iterations (and what a checkpoint holds).

    Attributes:
      policy: Gaussian policy parameters (:func:`algos.networks.policy_init`).
      value: value-baseline parameters (``()`` for ``bc``).
      value_opt: its Adam state.
      policy_opt: the policy's Adam state (``bc`` only; ``()`` otherwise).
      ng: natural-gradient state.
      aux: the algorithm term's state (SOIL's inverse model and buffer, GAIL+'s discriminator).
      best_policy: the policy with the best mean training return so far (the policy that
        collected those samples), or the last policy for ``bc``.
      best_return: that return.
      hparams: sweepable scalars by config key (``"trpo.max_kl"``, ``"dapg.lambda0"``...).
      key: PRNG key of the next iteration.
      iteration: iterations done.
    """

    policy: dict
    value: Any
    value_opt: Any
    policy_opt: Any
    ng: Any
    aux: Any
    best_policy: dict
    best_return: jax.Array
    hparams: dict[str, jax.Array]
    key: jax.Array
    iteration: jax.Array


def _fresh_state(policy: dict, hparams: dict, key: jax.Array, **parts: Any) -> TrainState:
    """A state before the first iteration; ``parts`` the trainer's models (others ``()``)."""
    empty = dict(value=(), value_opt=(), policy_opt=(), ng=(), aux=())
    return TrainState(
        policy=policy,
        best_policy=policy,
        best_return=jnp.full((), -jnp.inf),
        hparams=hparams,
        key=key,
        iteration=jnp.zeros((), jnp.int32),
        **(empty | parts),
    )


class TrainFns(NamedTuple):
    """Pure functions of one configured trainer (jit and vmap them as needed).

    Attributes:
      init: ``init(key, hparams=None) -> TrainState``; ``hparams`` overrides sweepable scalars
        (keys of ``default_hparams``; values may be traced, e.g. vmapped).
      run: ``run(state, num_iters) -> (state, metrics)``; ``num_iters`` is static and a
        multiple of ``cfg.eval_every``.
      step: ``step(state) -> (state, metrics)``: one training iteration, no evaluation.
      evaluate: ``evaluate(state) -> (state, metrics)``: ``eval_episodes`` mean-action episodes.
      default_hparams: the sweepable scalars and their config values.
    """

    init: Callable[..., TrainState]
    run: Callable[[TrainState, int], tuple[TrainState, dict]]
    step: Callable[[TrainState], tuple[TrainState, dict]]
    evaluate: Callable[[TrainState], tuple[TrainState, dict]]
    default_hparams: dict[str, float]


# ----------------------------------------------------------------------------- streaming


def _make_emit(callback: Callback | None) -> Callable[[dict], None]:
    """A traced ``emit(metrics)`` calling ``callback`` on the host as the program runs.

    ``jax.debug.callback`` alone would call the host once per vmapped element; the custom
    vmap rule instead forwards the whole batch in one call.
    """
    if callback is None:
        return lambda metrics: None

    def host(metrics):
        callback({k: np.asarray(v) for k, v in metrics.items()})

    @jax.custom_batching.custom_vmap
    def emit(metrics):
        jax.debug.callback(host, metrics)
        return jnp.zeros((), jnp.int32)

    @emit.def_vmap
    def _emit_vmap(axis_size, in_batched, metrics):
        (batched,) = in_batched
        metrics = jax.tree.map(
            lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)),
            metrics,
            batched,
        )
        return emit(metrics), False

    def emit_metrics(metrics):
        emit(metrics)

    return emit_metrics


def print_progress(metrics: Mapping[str, np.ndarray]) -> None:
    """A ready callback: one line per iteration (means over vmapped seeds)."""
    it = int(np.max(metrics["iteration"]))
    shown = [k for k in metrics if k != "iteration"]
    preferred = ["eval/return", "eval/success", "train/return", "train/success", "trpo/kl", "bc/loss"]
    keys = [k for k in preferred if k in metrics] or shown[:4]
    body = "  ".join(f"{k} {float(np.mean(metrics[k])):.4g}" for k in keys)
    print(f"iter {it:5d}  {body}", flush=True)


# ----------------------------------------------------------------------------- construction


def _check_env(env: Any) -> tuple[int, int, int]:
    missing = [a for a in ("reset", "step", "observation_size", "action_size", "horizon") if not hasattr(env, a)]
    if missing:
        raise TypeError(f"env {type(env).__name__} lacks {missing} of the envs.base contract")
    sizes = (int(env.observation_size), int(env.action_size), int(env.horizon))
    if min(sizes) <= 0:
        raise ValueError(f"env sizes (observation, action, horizon) must be positive, got {sizes}")
    return sizes


def _prepare_demos(cfg: TrainConfig, demos: Demos | Mapping | None, obs_size: int, act_size: int) -> FlatDemos | None:
    if cfg.algo == "trpo":
        if demos is not None:
            raise ValueError("trpo learns from rewards only; pass demos=None or use dapg/soil/gail/bc")
        return None
    if demos is None:
        raise ValueError(f"{cfg.algo} needs demos (observations, actions, mask); got None")
    demos = as_demos(demos)
    if demos.observations.shape[-1] != obs_size or demos.actions.shape[-1] != act_size:
        raise ValueError(
            f"demos have obs/action sizes {demos.observations.shape[-1]}/{demos.actions.shape[-1]} "
            f"but the env has {obs_size}/{act_size}"
        )
    return flatten_demos(demos)


def _make_term(cfg: TrainConfig, flat: FlatDemos | None, obs_size: int, act_size: int) -> common.Term:
    if isinstance(cfg, DAPGTrainConfig):
        return dapg_term(cfg, flat)
    if isinstance(cfg, SOILTrainConfig):
        return soil_term(cfg, flat, obs_size, act_size)
    if isinstance(cfg, GAILTrainConfig):
        return gail_term(cfg, flat, obs_size, act_size)
    return common.trpo_term(obs_size, act_size)


def _step_normalization(cfg: TrainConfig, flat: FlatDemos | None, act_size: int) -> bc.Normalization | None:
    """The coordinates of the natural-gradient step (``trpo.normalize``): None for raw ones."""
    if not cfg.trpo.normalize:
        return None
    if isinstance(cfg, SOILTrainConfig):  # SOIL sees the demos' states, not their actions
        return bc.obs_normalization(jnp.asarray(flat.obs), act_size)
    return bc.demo_normalization(jnp.asarray(flat.obs), jnp.asarray(flat.actions))


def _resolve_hparams(defaults: Mapping[str, float], given: Mapping[str, Any] | None) -> dict[str, jax.Array]:
    given = dict(given or {})
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise ValueError(f"unknown hparams {unknown}; sweepable keys: {sorted(defaults)}")
    merged = {**defaults, **given}
    return {k: jnp.asarray(v, jnp.float32) for k, v in merged.items()}


def make_train_fns(
    cfg: TrainConfig,
    env: Any,
    demos: Demos | Mapping | None = None,
    *,
    callback: Callback | None = None,
) -> TrainFns:
    """Builds ``init``/``run``/``step``/``evaluate`` of trainer ``cfg.algo`` (see the module docstring).

    Args:
      cfg: from :func:`algos.default_config` (plus overrides).
      env: an env following ``envs.base``.
      demos: :class:`algos.demos.Demos` or a dict with ``observations [N, T, obs]``,
        ``actions [N, T, act]``, ``mask [N, T]``; required by all but ``trpo``.
      callback: called on the host with each iteration's metrics while the program runs.
    """
    validate(cfg)
    obs_size, act_size, horizon = _check_env(env)
    flat = _prepare_demos(cfg, demos, obs_size, act_size)
    emit = _make_emit(callback)
    pcfg = cfg.policy

    def new_policy(key):
        return networks.policy_init(key, obs_size, act_size, pcfg.hidden, pcfg.init_log_std, pcfg.last_layer_scale)

    def evaluate(state: TrainState) -> tuple[TrainState, dict]:
        key, k = jax.random.split(state.key)
        traj = rollout.rollout(env, state.policy, k, cfg.eval_episodes, deterministic=True)
        metrics = {"iteration": state.iteration - 1, **rollout.episode_stats(traj, "eval")}
        emit(metrics)
        return state.replace(key=key), metrics

    if isinstance(cfg, BCTrainConfig):
        init, iteration, defaults = _bc_fns(cfg, flat, new_policy, emit)
    else:
        init, iteration, defaults = _on_policy_fns(cfg, env, flat, new_policy, emit, obs_size, act_size, horizon)

    def init_state(key: jax.Array, hparams: Mapping[str, Any] | None = None) -> TrainState:
        return init(key, _resolve_hparams(defaults, hparams))

    def run(state: TrainState, num_iters: int) -> tuple[TrainState, dict]:
        if num_iters <= 0 or num_iters % cfg.eval_every:
            raise ValueError(
                f"num_iters ({num_iters}) must be a positive multiple of eval_every ({cfg.eval_every})"
            )

        def block(state, _):
            state, train_metrics = jax.lax.scan(lambda s, _: iteration(s), state, None, cfg.eval_every)
            state, eval_metrics = evaluate(state)
            return state, (train_metrics, eval_metrics)

        state, (train_m, eval_m) = jax.lax.scan(block, state, None, num_iters // cfg.eval_every)
        train_m = jax.tree.map(lambda x: x.reshape((num_iters,) + x.shape[2:]), train_m)
        return state, {"train": train_m, "eval": eval_m}

    return TrainFns(
        init=init_state, run=run, step=iteration, evaluate=evaluate, default_hparams=dict(defaults)
    )


def make_train(
    cfg: TrainConfig,
    env: Any,
    demos: Demos | Mapping | None = None,
    *,
    callback: Callback | None = None,
) -> Callable[..., tuple[TrainState, dict]]:
    """``train(key, hparams=None) -> (state, metrics)``: ``cfg.num_iters`` iterations.

    Pure and traceable: ``jax.jit(train)``, ``jax.jit(jax.vmap(train))(keys)``. See
    :func:`make_train_fns` for the arguments and the module docstring for the metrics.
    """
    fns = make_train_fns(cfg, env, demos, callback=callback)

    def train(key: jax.Array, hparams: Mapping[str, Any] | None = None):
        return fns.run(fns.init(key, hparams), cfg.num_iters)

    return train


# ----------------------------------------------------------------------------- on-policy


def _on_policy_fns(cfg, env, flat, new_policy, emit, obs_size, act_size, horizon):
    term = _make_term(cfg, flat, obs_size, act_size)
    vcfg, tcfg = cfg.value, cfg.trpo
    value_opt = common.adam(vcfg.learning_rate, vcfg.weight_decay)
    norm = _step_normalization(cfg, flat, act_size)

    # The state holds the plain policy; the step reads it in normalised coordinates (raw ones
    # when ``norm`` is None), where the same network is ``apply`` of the unfolded parameters.
    apply = networks.normalized_policy_apply(norm)
    ng = trpo.natural_gradient(
        apply,
        cg_iters=tcfg.cg_iters,
        cg_tol=tcfg.cg_tol,
        backtracks=tcfg.backtracks,
        accept_ratio=tcfg.accept_ratio,
        kl_tolerance=tcfg.kl_tolerance,
    )
    defaults = {k: getattr(tcfg, k.split(".")[1]) for k in TRPO_HPARAMS} | term.hparams
    n_samples = cfg.num_traj * horizon
    t_index = jnp.arange(horizon)

    vnorm = bc.mean_std(jnp.asarray(flat.obs)) if vcfg.normalize else None

    def features(obs, t):
        return networks.value_features(obs, t, vcfg.obs_clip, vcfg.time_scale, vnorm)

    def init(key, hparams):
        k_pol, k_val, k_aux, k_prep, key = jax.random.split(key, 5)
        policy = term.prepare_policy(k_prep, new_policy(k_pol))
        value = networks.value_init(k_val, obs_size, vcfg.hidden)
        return _fresh_state(
            policy,
            hparams,
            key,
            value=value,
            value_opt=value_opt.init(value),
            ng=ng.init(policy),
            aux=term.init(k_aux),
        )

    def iteration(state: TrainState) -> tuple[TrainState, dict]:
        hp = state.hparams
        key, k_roll, k_term, k_value = jax.random.split(state.key, 4)
        traj = rollout.rollout(env, state.policy, k_roll, cfg.num_traj)

        feats = features(traj.obs, t_index)
        values = networks.value_apply(state.value, feats)
        last_values = networks.value_apply(state.value, features(traj.last_obs, horizon))
        adv, returns = common.gae(traj.rewards, values, last_values, hp["trpo.gamma"], hp["trpo.gae_lambda"])
        adv = common.whiten(adv).reshape(-1)

        aux, out, term_metrics = term.apply(state.aux, k_term, traj, adv, state.iteration, hp)
        obs = jnp.concatenate([traj.obs.reshape(n_samples, obs_size), out.extra_obs])
        actions = jnp.concatenate([traj.actions.reshape(n_samples, act_size), out.extra_actions])
        # Sums over all samples divided by the policy-sample count: the reference's
        # (N_all / N_policy) * mean over all samples.
        weights = jnp.concatenate([out.advantages, out.extra_advantages]) / n_samples
        params = bc.unfold(state.policy, norm)
        batch = trpo.make_policy_batch(apply, params, obs, actions, weights, n_samples)
        params, ng_state, info = ng.update(
            params, state.ng, batch, max_kl=hp["trpo.max_kl"], damping=hp["trpo.damping"]
        )
        policy = networks.clamp_log_std(bc.fold(params, norm), cfg.policy.min_log_std)

        flat_feats = feats.reshape(n_samples, -1)
        flat_returns = returns.reshape(n_samples)
        idx = common.epoch_indices(k_value, n_samples, vcfg.batch_size, vcfg.epochs)
        value, v_opt, v_loss = common.fit(
            lambda p, b: jnp.mean((networks.value_apply(p, b[0]) - b[1]) ** 2),
            value_opt,
            state.value,
            state.value_opt,
            lambda i: (flat_feats[idx[i]], flat_returns[idx[i]]),
            idx.shape[0],
        )

        stats = rollout.episode_stats(traj, "train")
        better = stats["train/return"] > state.best_return
        metrics = {
            "iteration": state.iteration,
            **stats,
            "trpo/kl": info.kl,
            "trpo/gain": info.gain,
            "trpo/expected_gain": info.expected_gain,
            "trpo/step_fraction": info.step_fraction,
            "trpo/line_search_evals": info.evaluations,
            "trpo/cg_residual": info.cg.residual,
            "trpo/grad_norm": info.grad_norm,
            "policy/log_std_mean": jnp.mean(policy["log_std"]),
            "value/loss": v_loss,
            # of the baseline used for this iteration's advantages (fit on the last one's samples)
            "value/explained_variance": common.explained_variance(values, returns),
            **term_metrics,
        }
        emit(metrics)
        new_state = state.replace(
            policy=policy,
            value=value,
            value_opt=v_opt,
            ng=ng_state,
            aux=aux,
            best_policy=jax.tree.map(lambda a, b: jnp.where(better, a, b), state.policy, state.best_policy),
            best_return=jnp.where(better, stats["train/return"], state.best_return),
            key=key,
            iteration=state.iteration + 1,
        )
        return new_state, metrics

    return init, iteration, defaults


# ----------------------------------------------------------------------------- bc


def _bc_fns(cfg: BCTrainConfig, flat: FlatDemos, new_policy, emit):
    demo_obs, demo_actions = jnp.asarray(flat.obs), jnp.asarray(flat.actions)
    optimizer = common.adam(cfg.bc.learning_rate)
    norm = bc.demo_normalization(demo_obs, demo_actions) if cfg.bc.normalize else None
    # The state holds the plain (folded) policy; Adam runs on the normalised parameters.

    def init(key, hparams):
        k_pol, key = jax.random.split(key)
        policy = bc.with_demo_log_std(new_policy(k_pol), demo_actions, cfg.bc, cfg.policy.min_log_std)
        return _fresh_state(bc.fold(policy, norm), hparams, key, policy_opt=optimizer.init(policy))

    def iteration(state: TrainState) -> tuple[TrainState, dict]:
        key, k = jax.random.split(state.key)
        policy, opt, loss = bc.fit_epochs(
            bc.unfold(state.policy, norm), state.policy_opt, optimizer, k, demo_obs, demo_actions, 1,
            cfg.bc.batch_size, norm,
        )
        policy = bc.fold(policy, norm)
        metrics = {"iteration": state.iteration, "bc/loss": loss}
        emit(metrics)
        new_state = state.replace(
            policy=policy, policy_opt=opt, best_policy=policy, key=key, iteration=state.iteration + 1
        )
        return new_state, metrics

    return init, iteration, {}


# ----------------------------------------------------------------------------- resumable runs


_JITTED: "weakref.WeakKeyDictionary[Callable, dict[bool, tuple[Callable, Callable]]]" = weakref.WeakKeyDictionary()


def _jitted(fns: TrainFns, batched: bool) -> tuple[Callable, Callable]:
    """Jitted ``init``/``run`` of ``fns``, made once so repeated resumes reuse the compilation."""
    per_fns = _JITTED.setdefault(fns.run, {})
    if batched not in per_fns:
        init = jax.vmap(fns.init, in_axes=(0, None)) if batched else fns.init
        run = jax.vmap(fns.run, in_axes=(0, None)) if batched else fns.run
        per_fns[batched] = (jax.jit(init), jax.jit(run, static_argnums=1))
    return per_fns[batched]


def check_resumable(cfg: TrainConfig, path: str | os.PathLike, key_prefix: str = "") -> None:
    """Raises if the checkpoint at ``path`` (if any) was written with another config.

    The configs may differ in ``num_iters`` alone. A key the checkpoint lacks (an option
    added after it was written) matches its default, since an option's default is the
    behaviour from before it existed. The error names each differing key (``key_prefix`` +
    its override name, e.g. ``train.`` in an experiment) with the checkpoint's value and the
    new one: a changed default or preset shows up there.
    """
    if not os.path.exists(path):
        return

    def flat(c: str) -> dict[str, Any]:  # the override syntax's keys, values as JSON gives them
        return config_lib.flatten_dict(json.loads(c)) if c else {}

    old = flat(checkpoint.read_metadata(path)["config"])
    if old:
        old = {**flat(checkpoint.config_json(type(cfg)())), **old}
    new = flat(checkpoint.config_json(cfg))
    diff = [f"{key_prefix}{k}: {old.get(k, '<absent>')!r} in the checkpoint, {new.get(k, '<absent>')!r} now"
            for k in sorted(set(old) | set(new)) if k != "num_iters" and old.get(k) != new.get(k)]
    if diff:
        raise ValueError(
            f"checkpoint {os.fspath(path)!r} was written with another config ({'; '.join(diff)}); "
            "remove it, or pass the same config (num_iters may differ) to continue")


def train_resumable(
    cfg: TrainConfig,
    fns: TrainFns,
    key: jax.Array,
    path: str | os.PathLike,
    *,
    chunk_iters: int,
    num_iters: int | None = None,
    hparams: Mapping[str, Any] | None = None,
    batched: bool = False,
) -> tuple[TrainState, list[dict]]:
    """Runs ``num_iters`` (default ``cfg.num_iters``) iterations in chunks, saving after each.

    If ``path`` already holds a checkpoint of the same config, the run continues from it, so
    a killed job restarted with the same arguments ends exactly where an uninterrupted one
    would. The configs may differ in ``num_iters`` alone (it only sets how long the loop
    runs): a finished run is extended by resuming it with a larger one.

    Args:
      cfg: the config ``fns`` was built from (stored in and checked against the checkpoint).
      fns: from :func:`make_train_fns`.
      key: PRNG key (``[S]`` keys when ``batched``).
      path: checkpoint file (``.npz``), written atomically.
      chunk_iters: iterations per compiled chunk (a multiple of ``cfg.eval_every``).
      hparams: as for ``fns.init``.
      batched: vmap the run over the leading axis of ``key`` (seeds).

    Returns:
      The final state and the metrics of the chunks run by this call.
    """
    total = cfg.num_iters if num_iters is None else num_iters
    init, run = _jitted(fns, batched)
    state = init(key, hparams)
    if os.path.exists(path):
        check_resumable(cfg, path)
        state = checkpoint.load(path, state)
    done = int(np.max(np.asarray(state.iteration)))
    history = []
    while done < total:
        n = min(chunk_iters, total - done)
        t0 = time.perf_counter()
        state, metrics = run(state, n)
        jax.block_until_ready(state)
        checkpoint.save(path, state, cfg)
        history.append(dict(metrics, seconds=time.perf_counter() - t0))
        done += n
    return state, history


__all__ = [
    "TrainState",
    "TrainFns",
    "check_resumable",
    "make_train",
    "make_train_fns",
    "print_progress",
    "train_resumable",
]
