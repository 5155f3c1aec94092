"""Advantage estimation and the minibatch Adam fit shared by the value baseline, BC, SOIL's
inverse model and GAIL+'s discriminator."""

from __future__ import annotations

from typing import Any, Callable, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct


def gae(
    rewards: jax.Array,
    values: jax.Array,
    last_values: jax.Array,
    gamma: float | jax.Array,
    lam: float | jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation for truncated (never terminal) episodes.

    The value of the state after the last step bootstraps both the advantages and the
    discounted returns, because DexMV episodes end by truncation at the horizon, not by
    reaching a terminal state.

    Args:
      rewards: ``[N, T]`` rewards.
      values: ``[N, T]`` V(s_t).
      last_values: ``[N]`` V(s_T) of the state reached after the last step.
      gamma: discount.
      lam: GAE lambda.

    Returns:
      advantages ``[N, T]`` and discounted returns ``[N, T]`` (the value targets).
    """
    next_values = jnp.concatenate([values[:, 1:], last_values[:, None]], axis=1)
    deltas = rewards + gamma * next_values - values

    def back(carry, x):
        adv, ret = carry
        delta, reward = x
        adv = delta + gamma * lam * adv
        ret = reward + gamma * ret
        return (adv, ret), (adv, ret)

    init = (jnp.zeros_like(last_values), last_values)
    _, (adv, ret) = jax.lax.scan(back, init, (deltas.T, rewards.T), reverse=True)
    return adv.T, ret.T


def whiten(x: jax.Array, eps: float = 1e-6) -> jax.Array:
    """(x - mean) / (std + eps) over all entries (mjrl's advantage normalisation)."""
    return (x - jnp.mean(x)) / (jnp.std(x) + eps)


def explained_variance(predicted: jax.Array, target: jax.Array) -> jax.Array:
    """1 - Var(target - predicted) / Var(target) over all entries: 1 for a perfect fit, 0 for
    one no better than the mean, negative for worse."""
    return 1.0 - jnp.var(target - predicted) / (jnp.var(target) + 1e-8)


def adam(learning_rate: float, weight_decay: float = 0.0) -> optax.GradientTransformation:
    """torch.optim.Adam: ``weight_decay`` is L2 added to the gradient before the moments."""
    if weight_decay:
        return optax.chain(optax.add_decayed_weights(weight_decay), optax.adam(learning_rate))
    return optax.adam(learning_rate)


def epoch_indices(key: jax.Array, n: int, batch_size: int, epochs: int) -> jax.Array:
    """Shuffled minibatch indices ``[epochs * ceil(n / batch_size), batch_size]``.

    Every sample appears in every epoch; the last minibatch of an epoch is filled up by
    wrapping around the epoch's permutation, so none is dropped.
    """
    if n <= 0:
        raise ValueError("cannot make minibatches of an empty dataset")
    per_epoch = -(-n // batch_size)
    slots = jnp.arange(per_epoch * batch_size) % n

    def one(k):
        return jax.random.permutation(k, n)[slots].reshape(per_epoch, batch_size)

    return jax.vmap(one)(jax.random.split(key, epochs)).reshape(-1, batch_size)


def fit(
    loss_fn: Callable[[Any, Any], jax.Array],
    optimizer: optax.GradientTransformation,
    params: Any,
    opt_state: Any,
    get_batch: Callable[[jax.Array], Any],
    num_steps: int,
) -> tuple[Any, Any, jax.Array]:
    """Runs ``num_steps`` optimiser steps as one ``lax.scan``.

    Args:
      loss_fn: ``loss_fn(params, batch) -> []``.
      optimizer: an optax transformation.
      params, opt_state: initial parameters and optimiser state.
      get_batch: ``get_batch(step) -> batch`` (gathers minibatch ``step``).
      num_steps: static number of steps.

    Returns:
      params, opt_state and the mean loss over the steps.
    """

    def step(carry, i):
        p, s = carry
        loss, grads = jax.value_and_grad(loss_fn)(p, get_batch(i))
        updates, s = optimizer.update(grads, s, p)
        return (optax.apply_updates(p, updates), s), loss

    (params, opt_state), losses = jax.lax.scan(step, (params, opt_state), jnp.arange(num_steps))
    return params, opt_state, jnp.mean(losses)


# ----------------------------------------------------------------------------- extra terms


@struct.dataclass
class TermOutput:
    """What an algorithm's extra term hands to the shared natural-gradient step.

    Attributes:
      advantages: ``[N * T]`` policy-sample advantages after the term (scaled, plus any bonus).
      extra_obs: ``[M, obs]`` extra samples (demos) appended to the policy samples; M may be 0.
      extra_actions: ``[M, act]``.
      extra_advantages: ``[M]``.
    """

    advantages: jax.Array
    extra_obs: jax.Array
    extra_actions: jax.Array
    extra_advantages: jax.Array


class Term(NamedTuple):
    """One algorithm's addition to TRPO: its auxiliary state and how it changes the samples.

    Attributes:
      init: ``init(key) -> aux`` (aux models, optimiser states, buffers; ``()`` if none).
      apply: ``apply(aux, key, traj, advantages [N*T], iteration, hparams)
        -> (aux, TermOutput, metrics)``; ``advantages`` are the whitened GAE advantages and
        ``iteration`` counts from 0 (the demo-weight exponent k).
      prepare_policy: ``prepare_policy(key, policy_params) -> policy_params`` at init
        (DAPG's optional BC pre-training); the identity otherwise.
      hparams: the term's sweepable scalars and their config values, ``{"dapg.lambda0": 0.1}``.
    """

    init: Callable[[jax.Array], Any]
    apply: Callable[..., tuple[Any, TermOutput, dict[str, jax.Array]]]
    prepare_policy: Callable[[jax.Array, dict], dict]
    hparams: dict[str, float]


def demo_weight(hparams: Mapping[str, jax.Array], prefix: str, iteration: jax.Array) -> jax.Array:
    """lambda0 * lambda1^k from ``<prefix>.lambda0`` and ``<prefix>.lambda1``."""
    return hparams[f"{prefix}.lambda0"] * hparams[f"{prefix}.lambda1"] ** iteration.astype(jnp.float32)


def policy_samples_only(advantages: jax.Array, obs_size: int, action_size: int) -> TermOutput:
    """A :class:`TermOutput` with no extra samples."""
    return TermOutput(
        advantages=advantages,
        extra_obs=jnp.zeros((0, obs_size)),
        extra_actions=jnp.zeros((0, action_size)),
        extra_advantages=jnp.zeros((0,)),
    )


def with_demo_samples(
    advantages: jax.Array,
    demo_obs: jax.Array,
    demo_actions: jax.Array,
    weight: jax.Array,
    adv_w: jax.Array,
) -> TermOutput:
    """DAPG's augmentation: demo samples with advantage ``weight``, all scaled by ``adv_w``."""
    return TermOutput(
        advantages=adv_w * advantages,
        extra_obs=demo_obs,
        extra_actions=demo_actions,
        extra_advantages=jnp.full((demo_obs.shape[0],), adv_w * weight),
    )


def trpo_term(obs_size: int, action_size: int) -> Term:
    """Plain TRPO: the whitened advantages unchanged, no extra samples."""

    def apply(aux, key, traj, advantages, iteration, hparams):
        del key, traj, iteration, hparams
        return aux, policy_samples_only(advantages, obs_size, action_size), {}

    return Term(init=lambda key: (), apply=apply, prepare_policy=lambda key, p: p, hparams={})
