"""Small MLPs as pure functions on plain pytrees: the policy, value baseline, inverse model and
discriminator.

Parameters are lists of ``{"w": [in, out], "b": [out]}`` dicts, so they vmap over seeds, ravel
into one vector for the natural gradient and serialise without a module system. Initialisation
follows PyTorch's ``nn.Linear`` default (uniform in +-1/sqrt(fan_in) for weights and biases), as
the reference's networks do.
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp

Params = list  # list[dict[str, jax.Array]]

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {"tanh": jnp.tanh, "relu": jax.nn.relu}


def mlp_init(key: jax.Array, sizes: Sequence[int], last_layer_scale: float = 1.0) -> Params:
    """Initialises an MLP with layer sizes ``sizes`` = (in, hidden..., out).

    Args:
      key: PRNG key.
      sizes: at least two sizes.
      last_layer_scale: factor on the last layer's weights and bias (the reference uses 0.01
        for the policy and the inverse model, so the initial outputs are near zero).
    """
    if len(sizes) < 2:
        raise ValueError(f"an MLP needs at least input and output sizes, got {tuple(sizes)}")
    layers = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        kw, kb = jax.random.split(k)
        bound = 1.0 / jnp.sqrt(n_in)
        w = jax.random.uniform(kw, (n_in, n_out), minval=-bound, maxval=bound)
        b = jax.random.uniform(kb, (n_out,), minval=-bound, maxval=bound)
        if i == len(sizes) - 2:
            w, b = w * last_layer_scale, b * last_layer_scale
        layers.append({"w": w, "b": b})
    return layers


def mlp_apply(params: Params, x: jax.Array, activation: str) -> jax.Array:
    """Applies the MLP to ``x`` ``[..., in]`` -> ``[..., out]`` (no activation on the output)."""
    act = ACTIVATIONS[activation]
    for layer in params[:-1]:
        x = act(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


# ----------------------------------------------------------------------------- policy


def policy_init(
    key: jax.Array,
    obs_size: int,
    action_size: int,
    hidden: Sequence[int],
    init_log_std: float,
    last_layer_scale: float,
) -> dict:
    """Gaussian MLP policy parameters ``{"mlp": [...], "log_std": [action_size]}``."""
    return {
        "mlp": mlp_init(key, (obs_size, *hidden, action_size), last_layer_scale),
        "log_std": jnp.full((action_size,), init_log_std, jnp.float32),
    }


def policy_apply(params: dict, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Mean ``[..., act]`` and the state-independent log std ``[act]`` for ``obs`` ``[..., obs]``."""
    return mlp_apply(params["mlp"], obs, "tanh"), params["log_std"]


def fold_normalization(
    params: dict, obs_shift: jax.Array, obs_scale: jax.Array, act_shift: jax.Array, act_scale: jax.Array
) -> dict:
    """The plain policy equal to ``params`` applied between input and output normalisation.

    ``mean(obs) = mlp((obs - obs_shift) / obs_scale) * act_scale + act_shift`` (mjrl's
    ``in_shift``/``out_scale`` transformations) becomes one MLP by rescaling the first layer's
    rows and the last layer's columns, so a normalised policy keeps the released DexMV format
    and the rest of the code never sees the statistics. The reparameterisation is linear in the
    weights, so exact natural-gradient steps after it are unchanged; TRPO's damped, 10-iteration
    CG solve converges differently on the folded weights, so its steps differ from mjrl's, which
    keeps the normalisation in the network during RL.

    Args:
      params: policy parameters (:func:`policy_init`), read as acting on normalised values.
      obs_shift, obs_scale: ``[obs]``; act_shift, act_scale: ``[act]`` (scales > 0).
    """
    mlp = [dict(layer) for layer in params["mlp"]]
    first = mlp[0]
    w = first["w"] / obs_scale[:, None]
    mlp[0] = {"w": w, "b": first["b"] - obs_shift @ w}
    last = mlp[-1]
    mlp[-1] = {"w": last["w"] * act_scale, "b": last["b"] * act_scale + act_shift}
    return dict(params, mlp=mlp)


def normalized_policy_apply(norm: tuple | None) -> Callable[[dict, jax.Array], tuple[jax.Array, jax.Array]]:
    """:func:`policy_apply` of parameters read in normalised coordinates.

    ``apply(params, obs) = policy_apply(fold_normalization(params, *norm), obs)``, so the
    unfolded parameters of a plain policy give the same outputs; with ``norm`` None it is
    :func:`policy_apply`. ``norm`` is ``(obs_shift, obs_scale, act_shift, act_scale)``.
    """
    if norm is None:
        return policy_apply
    return lambda params, obs: policy_apply(fold_normalization(params, *norm), obs)


def unfold_normalization(
    params: dict, obs_shift: jax.Array, obs_scale: jax.Array, act_shift: jax.Array, act_scale: jax.Array
) -> dict:
    """The inverse of :func:`fold_normalization` (same arguments)."""
    mlp = [dict(layer) for layer in params["mlp"]]
    last = mlp[-1]
    mlp[-1] = {"w": last["w"] / act_scale, "b": (last["b"] - act_shift) / act_scale}
    first = mlp[0]
    mlp[0] = {"w": first["w"] * obs_scale[:, None], "b": first["b"] + obs_shift @ first["w"]}
    return dict(params, mlp=mlp)


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, action: jax.Array) -> jax.Array:
    """Log density of ``action`` ``[..., act]`` under a diagonal Gaussian -> ``[...]``."""
    z = (action - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)


def gaussian_kl(
    mean0: jax.Array, log_std0: jax.Array, mean1: jax.Array, log_std1: jax.Array
) -> jax.Array:
    """KL(N0 || N1) of diagonal Gaussians, summed over the last axis -> ``[...]``."""
    var0, var1 = jnp.exp(2.0 * log_std0), jnp.exp(2.0 * log_std1)
    return jnp.sum(log_std1 - log_std0 + (var0 + (mean0 - mean1) ** 2) / (2.0 * var1) - 0.5, -1)


def gaussian_sample(mean: jax.Array, log_std: jax.Array, key: jax.Array) -> jax.Array:
    """One draw ``[..., act]`` (unclipped: the env clips actions to [-1, 1])."""
    return mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype)


def clamp_log_std(params: dict, min_log_std: float) -> dict:
    return dict(params, log_std=jnp.maximum(params["log_std"], min_log_std))


# ----------------------------------------------------------------------------- value


def value_features(obs: jax.Array, t: jax.Array, obs_clip: float, time_scale: float,
                   norm: tuple[jax.Array, jax.Array] | None = None) -> jax.Array:
    """mjrl's baseline features: ``[..., obs + 4]`` = clip(obs)/clip and (t/scale)^1..4.

    Args:
      obs: ``[..., obs]`` observations.
      t: ``[...]`` step index within the episode (broadcast against ``obs[..., 0]``).
      norm: ``(shift [obs], scale [obs])``: standardise ``obs`` by them before the clip
        (``value.normalize``); None reads them as they are, as mjrl does.
    """
    if norm is not None:
        obs = (obs - norm[0]) / norm[1]
    o = jnp.clip(obs, -obs_clip, obs_clip) / obs_clip
    tt = jnp.broadcast_to(jnp.asarray(t, o.dtype) / time_scale, o.shape[:-1])[..., None]
    return jnp.concatenate([o, tt, tt**2, tt**3, tt**4], axis=-1)


def value_init(key: jax.Array, obs_size: int, hidden: Sequence[int]) -> Params:
    return mlp_init(key, (obs_size + 4, *hidden, 1))


def value_apply(params: Params, features: jax.Array) -> jax.Array:
    """Value ``[...]`` of features ``[..., obs + 4]`` (see :func:`value_features`)."""
    return mlp_apply(params, features, "relu")[..., 0]
