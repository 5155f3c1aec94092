"""Behaviour cloning: MSE between the policy mean and the demo actions (mjrl ``BC``).

Used as the ``bc`` trainer (one epoch per iteration) and as DAPG's optional pre-training.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from algos import common, networks
from algos.config import BCConfig


def bc_loss(policy_params: dict, batch: tuple[jax.Array, jax.Array]) -> jax.Array:
    """Mean squared error of the policy mean on ``(obs [B, obs], actions [B, act])``."""
    obs, actions = batch
    mean, _ = networks.policy_apply(policy_params, obs)
    return jnp.mean((mean - actions) ** 2)


def log_std_from_demos(actions: jax.Array, min_log_std: float) -> jax.Array:
    """log of the per-dimension demo action std ``[act]``, floored at ``min_log_std``."""
    return jnp.maximum(jnp.log(jnp.std(actions, axis=0) + 1e-8), min_log_std)


def fit_epochs(
    policy_params: dict,
    opt_state: optax.OptState,
    optimizer: optax.GradientTransformation,
    key: jax.Array,
    obs: jax.Array,
    actions: jax.Array,
    epochs: int,
    batch_size: int,
) -> tuple[dict, optax.OptState, jax.Array]:
    """``epochs`` shuffled epochs of minibatch Adam on the BC loss.

    Args:
      obs: ``[M, obs]`` demo states; actions: ``[M, act]`` demo actions.

    Returns:
      params, opt_state and the mean loss.
    """
    idx = common.epoch_indices(key, obs.shape[0], batch_size, epochs)
    return common.fit(
        bc_loss,
        optimizer,
        policy_params,
        opt_state,
        lambda i: (obs[idx[i]], actions[idx[i]]),
        idx.shape[0],
    )


def pretrain(
    key: jax.Array,
    policy_params: dict,
    obs: jax.Array,
    actions: jax.Array,
    cfg: BCConfig,
    min_log_std: float,
) -> dict:
    """``cfg.epochs`` epochs of BC from a fresh Adam; sets log_std from the demos if asked."""
    optimizer = common.adam(cfg.learning_rate)
    policy_params, _, _ = fit_epochs(
        policy_params, optimizer.init(policy_params), optimizer, key, obs, actions,
        cfg.epochs, cfg.batch_size,
    )
    if cfg.set_log_std:
        policy_params = dict(policy_params, log_std=log_std_from_demos(actions, min_log_std))
    return policy_params
