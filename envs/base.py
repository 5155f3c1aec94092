"""The functional environment contract every task, trainer, script and notebook uses.

An env is an object holding static data (the compiled model, config, constants) with two pure
functions::

    state = env.reset(key)            # key: PRNG key            -> State (unbatched)
    state = env.step(state, action)   # action: [action_size] in [-1, 1]

Both are traceable: ``jax.jit(jax.vmap(env.step))`` runs a batch. Episodes never terminate
early in DexMV; ``done`` becomes 1 when ``info["steps"]`` reaches ``env.horizon`` (the
:class:`EpisodeWrapper` adds this to any env) and :class:`AutoResetWrapper` restarts it.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class State:
    """One environment state (leading batch axes when vmapped).

    Attributes:
      physics: backend physics state (a pytree; see ``envs.physics``).
      obs: ``[observation_size]`` observation.
      reward: ``[]`` reward of the last step.
      done: ``[]`` 1.0 when the episode ended at this step.
      metrics: named scalars, at least ``success`` and the reward terms ``reward/<name>``.
      info: bookkeeping carried between steps (``steps``, ``target``, reset keys, ...).
    """

    physics: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)


class Env(Protocol):
    """What every env exposes (static attributes plus the two pure functions)."""

    @property
    def observation_size(self) -> int: ...

    @property
    def action_size(self) -> int: ...

    @property
    def horizon(self) -> int: ...

    def reset(self, key: jax.Array) -> State: ...

    def step(self, state: State, action: jax.Array) -> State: ...


class Wrapper:
    """Forwards every attribute to the wrapped env."""

    def __init__(self, env: Any):
        self.env = env

    def reset(self, key: jax.Array) -> State:
        return self.env.reset(key)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, action)

    @property
    def unwrapped(self) -> Any:
        return getattr(self.env, "unwrapped", self.env)

    def __getattr__(self, name: str) -> Any:
        if name == "env":  # not yet set during unpickling
            raise AttributeError(name)
        return getattr(self.env, name)


class EpisodeWrapper(Wrapper):
    """Counts steps and sets ``done`` and ``info["truncation"]`` at ``episode_length``."""

    def __init__(self, env: Any, episode_length: int | None = None):
        super().__init__(env)
        self.episode_length = int(episode_length or env.horizon)

    @property
    def horizon(self) -> int:
        return self.episode_length

    def reset(self, key: jax.Array) -> State:
        state = self.env.reset(key)
        info = dict(state.info, steps=jnp.zeros((), jnp.int32), truncation=jnp.zeros(()))
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        steps = state.info["steps"] + 1
        nstate = self.env.step(state, action)
        # Truncation (not termination): value bootstrapping needs to tell them apart.
        truncation = (steps >= self.episode_length).astype(jnp.float32)
        done = jnp.maximum(nstate.done, truncation)
        info = dict(nstate.info, steps=steps, truncation=truncation)
        return nstate.replace(done=done, info=info)


class AutoResetWrapper(Wrapper):
    """Resets an env whose ``done`` is set, keeping the batch shape (use inside vmap).

    The reset key is split from ``info["reset_key"]`` so auto-resets stay deterministic.
    """

    def reset(self, key: jax.Array) -> State:
        key, sub = jax.random.split(key)
        state = self.env.reset(sub)
        return state.replace(info=dict(state.info, reset_key=key))

    def step(self, state: State, action: jax.Array) -> State:
        state = state.replace(done=jnp.zeros_like(state.done))
        nstate = self.env.step(state, action)
        key, sub = jax.random.split(nstate.info["reset_key"])
        fresh = self.env.reset(sub)
        fresh = fresh.replace(info=dict(fresh.info, reset_key=key))
        done = nstate.done > 0

        def pick(new, old):
            return jnp.where(done, new, old)

        # obs/physics/info restart; reward, done and metrics keep the finished step's values.
        physics = jax.tree.map(pick, fresh.physics, nstate.physics)
        obs = pick(fresh.obs, nstate.obs)
        info = jax.tree.map(pick, fresh.info, dict(nstate.info, reset_key=key))
        return nstate.replace(physics=physics, obs=obs, info=info)
