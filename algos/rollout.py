"""Fixed-horizon rollouts: ``lax.scan`` over ``env.horizon`` steps of a vmapped env.

DexMV episodes never terminate early, so every trajectory runs the full horizon from a fresh
reset and ``done`` is not consulted. The env is stepped under ``jax.vmap`` so a batched
backend (the native MuJoCo engine behind ``jax.pure_callback``) receives the whole batch in
one call per step.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from algos import networks


@struct.dataclass
class Trajectories:
    """A batch of fixed-horizon trajectories.

    Attributes:
      obs: ``[N, T, obs]`` observation before each step.
      actions: ``[N, T, act]`` actions taken (unclipped samples; the env clips).
      rewards: ``[N, T]``.
      last_obs: ``[N, obs]`` observation after the last step (bootstraps the value).
      metrics: env ``metrics`` after each step, each ``[N, T]`` (``success``, reward terms).
    """

    obs: jax.Array
    actions: jax.Array
    rewards: jax.Array
    last_obs: jax.Array
    metrics: dict[str, jax.Array]


def rollout(
    env: Any,
    policy_params: dict,
    key: jax.Array,
    num_traj: int,
    *,
    deterministic: bool = False,
) -> Trajectories:
    """Runs ``num_traj`` episodes of ``env.horizon`` steps with the Gaussian policy.

    Args:
      env: an env following ``envs.base`` (``reset``, ``step``, ``horizon``).
      policy_params: see :func:`algos.networks.policy_init`.
      key: PRNG key (resets and action noise).
      num_traj: static batch size.
      deterministic: act with the policy mean (evaluation) instead of sampling.
    """
    key_reset, key_steps = jax.random.split(key)
    state = jax.vmap(env.reset)(jax.random.split(key_reset, num_traj))

    def step(state, k):
        obs = state.obs
        mean, log_std = networks.policy_apply(policy_params, obs)
        action = mean if deterministic else networks.gaussian_sample(mean, log_std, k)
        state = jax.vmap(env.step)(state, action)
        return state, (obs, action, state.reward, dict(state.metrics))

    state, (obs, actions, rewards, metrics) = jax.lax.scan(
        step, state, jax.random.split(key_steps, int(env.horizon))
    )
    return Trajectories(
        obs=jnp.swapaxes(obs, 0, 1),
        actions=jnp.swapaxes(actions, 0, 1),
        rewards=jnp.swapaxes(rewards, 0, 1),
        last_obs=state.obs,
        metrics=jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), metrics),
    )


def episode_stats(traj: Trajectories, prefix: str) -> dict[str, jax.Array]:
    """Return statistics and the env metrics, averaged over the trajectories.

    Keys: ``<prefix>/return`` (mean undiscounted return), ``return_std/min/max``; for each env
    metric ``<prefix>/<name>`` its value after the last step (DexMV's success is judged at the
    end of the episode) and ``<prefix>/<name>_mean`` its mean over the episode (the reward
    terms' per-step average).
    """
    returns = jnp.sum(traj.rewards, axis=1)
    out = {
        f"{prefix}/return": jnp.mean(returns),
        f"{prefix}/return_std": jnp.std(returns),
        f"{prefix}/return_min": jnp.min(returns),
        f"{prefix}/return_max": jnp.max(returns),
    }
    for name, value in traj.metrics.items():
        value = jnp.asarray(value, jnp.float32)
        out[f"{prefix}/{name}"] = jnp.mean(value[:, -1])
        out[f"{prefix}/{name}_mean"] = jnp.mean(value)
    return out
