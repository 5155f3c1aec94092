"""Behaviour cloning: MSE between the policy mean and the demo actions (mjrl ``BC``).

Used as the ``bc`` trainer (one epoch per iteration) and as DAPG's optional pre-training.
With ``BCConfig.normalize`` the fit runs on demo-normalised inputs and outputs (mjrl's
``set_transformations``, which DexMV's BC pre-training applies) and the result is folded back
into a plain MLP (:func:`algos.networks.fold_normalization`).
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


# Floor of the normalisation's per-dimension std (m, rad or normalised action units): a
# dimension nearly constant across the demos is not amplified more than 100x in rollouts.
MIN_NORM_STD = 1e-2

Normalization = tuple  # (obs_shift [obs], obs_scale [obs], act_shift [act], act_scale [act])


def mean_std(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Mean and std (floored at :data:`MIN_NORM_STD`) over the rows of ``x [M, n]``."""
    return jnp.mean(x, axis=0), jnp.maximum(jnp.std(x, axis=0), MIN_NORM_STD)


def demo_normalization(obs: jax.Array, actions: jax.Array) -> Normalization:
    """Mean and std (floored at :data:`MIN_NORM_STD`) of ``obs [M, obs]`` and ``actions [M, act]``."""
    return (*mean_std(obs), *mean_std(actions))


def obs_normalization(obs: jax.Array, action_size: int) -> Normalization:
    """Input statistics of ``obs [M, obs]`` with the identity on ``action_size`` outputs."""
    shift, scale = mean_std(obs)
    return shift, scale, jnp.zeros((action_size,)), jnp.ones((action_size,))


def fold(policy_params: dict, norm: Normalization | None) -> dict:
    """The plain policy of normalised ``policy_params`` (unchanged when ``norm`` is None)."""
    return policy_params if norm is None else networks.fold_normalization(policy_params, *norm)


def unfold(policy_params: dict, norm: Normalization | None) -> dict:
    """The inverse of :func:`fold`."""
    return policy_params if norm is None else networks.unfold_normalization(policy_params, *norm)


def log_std_from_demos(actions: jax.Array, min_log_std: float, offset: float = 0.0) -> jax.Array:
    """log of the per-dimension demo action std plus ``offset`` ``[act]``, floored at ``min_log_std``."""
    return jnp.maximum(jnp.log(jnp.std(actions, axis=0) + 1e-8) + offset, min_log_std)


def with_demo_log_std(policy_params: dict, actions: jax.Array, cfg: BCConfig, min_log_std: float) -> dict:
    """``policy_params`` with log_std set from the demo ``actions [M, act]`` if ``cfg.set_log_std``."""
    if not cfg.set_log_std:
        return policy_params
    return dict(policy_params, log_std=log_std_from_demos(actions, min_log_std, cfg.log_std_offset))


def fit_epochs(
    policy_params: dict,
    opt_state: optax.OptState,
    optimizer: optax.GradientTransformation,
    key: jax.Array,
    obs: jax.Array,
    actions: jax.Array,
    epochs: int,
    batch_size: int,
    norm: Normalization | None = None,
) -> tuple[dict, optax.OptState, jax.Array]:
    """``epochs`` shuffled epochs of minibatch Adam on the BC loss.

    Args:
      obs: ``[M, obs]`` demo states; actions: ``[M, act]`` demo actions.
      norm: if given, ``policy_params`` act on normalised values (the loss is still the MSE
        in action units, as mjrl's); fold them with :func:`fold`.

    Returns:
      params, opt_state and the mean loss.
    """
    idx = common.epoch_indices(key, obs.shape[0], batch_size, epochs)
    return common.fit(
        lambda p, batch: bc_loss(fold(p, norm), batch),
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
    """``cfg.epochs`` epochs of BC from a fresh Adam; sets log_std from the demos if asked.

    With ``cfg.normalize`` the fresh ``policy_params`` are read as acting on normalised values
    (so their near-zero initial output is the mean demo action) and are returned folded.
    """
    optimizer = common.adam(cfg.learning_rate)
    norm = demo_normalization(obs, actions) if cfg.normalize else None
    policy_params, _, _ = fit_epochs(
        policy_params, optimizer.init(policy_params), optimizer, key, obs, actions,
        cfg.epochs, cfg.batch_size, norm,
    )
    return with_demo_log_std(fold(policy_params, norm), actions, cfg, min_log_std)
