"""SOIL: an inverse model f(s_t, s_t+1) -> a_t, trained online on the policy's transitions,
labels the demo states with actions, which then enter the gradient as in DAPG.

The inverse model's replay buffer is a fixed-size ring buffer inside the train state, so it is
checkpointed and vmapped with everything else.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from algos import common, networks
from algos.config import SOILTrainConfig
from algos.demos import FlatDemos


@struct.dataclass
class RingBuffer:
    """Fixed-capacity FIFO of rows.

    Attributes:
      data: pytree of ``[capacity, ...]`` arrays.
      ptr: ``[]`` next row to write.
      size: ``[]`` rows filled so far (at most capacity).
    """

    data: Any
    ptr: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def ring_buffer(capacity: int, example: Any) -> RingBuffer:
    """An empty buffer whose rows look like ``example`` (a pytree of per-row arrays)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return RingBuffer(data=data, ptr=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def buffer_add(buffer: RingBuffer, rows: Any) -> RingBuffer:
    """Appends ``rows`` (pytree of ``[B, ...]``), overwriting the oldest rows when full."""
    cap = buffer.capacity
    b = jax.tree.leaves(rows)[0].shape[0]
    if b > cap:  # only the newest `cap` rows survive; writing all would scatter duplicates
        rows = jax.tree.map(lambda x: x[b - cap :], rows)
        b = cap
    idx = (buffer.ptr + jnp.arange(b)) % cap
    data = jax.tree.map(lambda d, x: d.at[idx].set(x), buffer.data, rows)
    return RingBuffer(data=data, ptr=(buffer.ptr + b) % cap, size=jnp.minimum(buffer.size + b, cap))


def buffer_sample_indices(buffer: RingBuffer, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Uniform row indices ``shape`` among the filled rows (with replacement)."""
    return jax.random.randint(key, shape, 0, jnp.maximum(buffer.size, 1))


def inverse_model_init(key, obs_size: int, action_size: int, hidden, last_layer_scale) -> list:
    return networks.mlp_init(key, (2 * obs_size, *hidden, action_size), last_layer_scale)


def inverse_model_apply(params: list, obs: jax.Array, next_obs: jax.Array) -> jax.Array:
    """Predicted action ``[..., act]`` from ``obs`` and ``next_obs`` ``[..., obs]``."""
    return networks.mlp_apply(params, jnp.concatenate([obs, next_obs], axis=-1), "tanh")


def inverse_model_loss(params: list, batch: tuple[jax.Array, jax.Array, jax.Array]) -> jax.Array:
    obs, next_obs, actions = batch
    return jnp.mean((inverse_model_apply(params, obs, next_obs) - actions) ** 2)


@struct.dataclass
class SOILState:
    params: list
    opt_state: optax.OptState
    buffer: RingBuffer


def fit_inverse_model(
    state: SOILState,
    optimizer: optax.GradientTransformation,
    key: jax.Array,
    steps: int,
    batch_size: int,
) -> tuple[SOILState, jax.Array]:
    """``steps`` Adam steps on minibatches drawn uniformly from the buffer."""
    idx = buffer_sample_indices(state.buffer, key, (steps, batch_size))
    data = state.buffer.data
    params, opt_state, loss = common.fit(
        inverse_model_loss,
        optimizer,
        state.params,
        state.opt_state,
        lambda i: jax.tree.map(lambda d: d[idx[i]], data),
        steps,
    )
    return state.replace(params=params, opt_state=opt_state), loss


def soil_term(cfg: SOILTrainConfig, demos: FlatDemos, obs_size: int, action_size: int) -> common.Term:
    c = cfg.soil
    if demos.pair_obs.shape[0] == 0:
        raise ValueError("SOIL needs demos with at least two consecutive valid steps")
    demo_obs = jnp.asarray(demos.pair_obs)
    demo_next_obs = jnp.asarray(demos.pair_next_obs)
    optimizer = common.adam(c.learning_rate, c.weight_decay)

    def init(key):
        params = inverse_model_init(key, obs_size, action_size, c.hidden, c.last_layer_scale)
        example = (jnp.zeros(obs_size), jnp.zeros(obs_size), jnp.zeros(action_size))
        return SOILState(params, optimizer.init(params), ring_buffer(c.buffer_size, example))

    def apply(aux: SOILState, key, traj, advantages, iteration, hparams):
        next_obs = jnp.concatenate([traj.obs[:, 1:], traj.last_obs[:, None]], axis=1)
        # The env clips actions to [-1, 1], so only the clipped action is identifiable from a
        # transition; labels beyond the box would only blur the regression.
        rows = (
            traj.obs.reshape(-1, obs_size),
            next_obs.reshape(-1, obs_size),
            jnp.clip(traj.actions, -1.0, 1.0).reshape(-1, action_size),
        )
        aux = aux.replace(buffer=buffer_add(aux.buffer, rows))
        aux, loss = fit_inverse_model(aux, optimizer, key, c.steps, c.batch_size)
        labels = inverse_model_apply(aux.params, demo_obs, demo_next_obs)
        weight = common.demo_weight(hparams, "soil", iteration)
        out = common.with_demo_samples(advantages, demo_obs, labels, weight, hparams["soil.adv_w"])
        return aux, out, {"soil/inverse_loss": loss, "soil/demo_weight": weight}

    return common.Term(
        init=init,
        apply=apply,
        prepare_policy=lambda key, p: p,
        hparams={f"soil.{k}": getattr(c, k) for k in ("lambda0", "lambda1", "adv_w")},
    )
