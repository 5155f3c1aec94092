"""GAIL+ (DexMV's ``DensityONPG``): a discriminator D(s, a), trained each iteration to tell
demo pairs (label 1) from policy pairs (label 0), adds lambda0 * lambda1^k * D(s, a) to the
whitened advantages. The environment reward stays in the advantages through GAE.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from algos import common, networks
from algos.config import GAILTrainConfig
from algos.demos import FlatDemos


def discriminator_init(key, obs_size: int, action_size: int, hidden) -> list:
    return networks.mlp_init(key, (obs_size + action_size, *hidden, 1))


def discriminator_logits(params: list, obs: jax.Array, actions: jax.Array) -> jax.Array:
    """Logits ``[...]`` of D(s, a) = sigmoid(logits) for ``obs`` ``[..., obs]``, ``actions``."""
    return networks.mlp_apply(params, jnp.concatenate([obs, actions], axis=-1), "relu")[..., 0]


def discriminator_loss(params: list, batch) -> jax.Array:
    """Binary cross-entropy, demo pairs labelled 1 and policy pairs 0, mean over the batch."""
    (pos_obs, pos_act), (neg_obs, neg_act) = batch
    logits = jnp.concatenate(
        [discriminator_logits(params, pos_obs, pos_act), discriminator_logits(params, neg_obs, neg_act)]
    )
    labels = jnp.concatenate([jnp.ones(pos_obs.shape[0]), jnp.zeros(neg_obs.shape[0])])
    return jnp.mean(optax.sigmoid_binary_cross_entropy(logits, labels))


@struct.dataclass
class GAILState:
    params: list
    opt_state: optax.OptState


def gail_term(cfg: GAILTrainConfig, demos: FlatDemos, obs_size: int, action_size: int) -> common.Term:
    c = cfg.gail
    demo_obs = jnp.asarray(demos.obs)
    demo_actions = jnp.asarray(demos.actions)
    n_pos = int(round(c.positive_fraction * c.batch_size))
    n_neg = c.batch_size - n_pos
    optimizer = common.adam(c.learning_rate)

    def init(key):
        params = discriminator_init(key, obs_size, action_size, c.hidden)
        return GAILState(params, optimizer.init(params))

    def apply(aux: GAILState, key, traj, advantages, iteration, hparams):
        obs = traj.obs.reshape(-1, obs_size)
        # Demo actions lie in [-1, 1]; unclipped policy samples would be told apart by their
        # magnitude alone, which the env never sees.
        actions = jnp.clip(traj.actions, -1.0, 1.0).reshape(-1, action_size)
        k_pos, k_neg = jax.random.split(key)
        pos = jax.random.randint(k_pos, (c.steps, n_pos), 0, demo_obs.shape[0])
        neg = jax.random.randint(k_neg, (c.steps, n_neg), 0, obs.shape[0])
        params, opt_state, loss = common.fit(
            discriminator_loss,
            optimizer,
            aux.params,
            aux.opt_state,
            lambda i: ((demo_obs[pos[i]], demo_actions[pos[i]]), (obs[neg[i]], actions[neg[i]])),
            c.steps,
        )
        score = jax.nn.sigmoid(discriminator_logits(params, obs, actions))
        weight = common.demo_weight(hparams, "gail", iteration)
        out = common.policy_samples_only(
            hparams["gail.adv_w"] * (advantages + weight * score), obs_size, action_size
        )
        metrics = {"gail/disc_loss": loss, "gail/score_mean": jnp.mean(score), "gail/weight": weight}
        return GAILState(params, opt_state), out, metrics

    return common.Term(
        init=init,
        apply=apply,
        prepare_policy=lambda key, p: p,
        hparams={f"gail.{k}": getattr(c, k) for k in ("lambda0", "lambda1", "adv_w")},
    )
