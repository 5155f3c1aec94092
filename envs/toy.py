"""Small, fast pure-jnp envs following ``envs.base``, for trainer tests and benchmarks.

``toy-pointmass``: a damped 2-D point mass pushed by a force in [-1, 1]^2 toward a random
target, with a fixed horizon and no early termination (like DexMV's tasks). Its reward mimics
relocate's shape: a small dense distance term and a larger bonus that grows near the target,
so reward alone gives a weak signal that good demonstrations improve on. A scripted PD expert
(:meth:`PointMass.expert_action`) produces near-perfect demos (:func:`expert_demos`).

``toy-linear``: a stable linear system with relocate's sizes (39-d obs, 30-d action, horizon
400) and nearly free "physics", to measure the trainers' update cost at the real shapes.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from envs.base import State


@struct.dataclass
class PointMassPhysics:
    pos: jax.Array  # [2]
    vel: jax.Array  # [2]
    target: jax.Array  # [2]


@dataclasses.dataclass(frozen=True)
class PointMassConfig:
    horizon: int = 50
    dt: float = 0.05
    force: float = 4.0  # acceleration per unit action
    damping: float = 2.0  # velocity damping rate (1/s)
    start_range: float = 0.2  # start position ~ U(-r, r)^2
    target_range: float = 0.8  # target ~ U(-r, r)^2
    reach: float = 0.1  # -reach * |pos - target|
    goal_radius: float = 0.1  # success radius; the bonus switches on inside it
    goal_bonus: float = 1.0
    goal_eps: float = 0.05  # bonus = goal_bonus * goal_eps / (|pos - target| + goal_eps)


class PointMass:
    """Point-mass reaching. obs ``[6]`` = (pos, vel, target - pos); action ``[2]``."""

    observation_size = 6
    action_size = 2

    def __init__(self, cfg: PointMassConfig | None = None, **overrides: Any):
        self.cfg = dataclasses.replace(cfg or PointMassConfig(), **overrides)

    @property
    def horizon(self) -> int:
        return self.cfg.horizon

    def _obs(self, p: PointMassPhysics) -> jax.Array:
        return jnp.concatenate([p.pos, p.vel, p.target - p.pos])

    def reset(self, key: jax.Array) -> State:
        k_pos, k_target = jax.random.split(key)
        c = self.cfg
        physics = PointMassPhysics(
            pos=jax.random.uniform(k_pos, (2,), minval=-c.start_range, maxval=c.start_range),
            vel=jnp.zeros(2),
            target=jax.random.uniform(k_target, (2,), minval=-c.target_range, maxval=c.target_range),
        )
        zero = jnp.zeros(())
        metrics = {"success": zero, "distance": zero, "reward/reach": zero, "reward/goal": zero}
        return State(
            physics=physics,
            obs=self._obs(physics),
            reward=zero,
            done=zero,
            metrics=metrics,
            info={"steps": jnp.zeros((), jnp.int32)},
        )

    def step(self, state: State, action: jax.Array) -> State:
        c = self.cfg
        p = state.physics
        a = jnp.clip(action, -1.0, 1.0)
        vel = p.vel + c.dt * (c.force * a - c.damping * p.vel)
        pos = p.pos + c.dt * vel
        physics = p.replace(pos=pos, vel=vel)
        dist = jnp.linalg.norm(pos - p.target)
        inside = dist < c.goal_radius
        reach = -c.reach * dist
        goal = jnp.where(inside, c.goal_bonus * c.goal_eps / (dist + c.goal_eps), 0.0)
        metrics = {
            "success": inside.astype(jnp.float32),
            "distance": dist,
            "reward/reach": reach,
            "reward/goal": goal,
        }
        return state.replace(
            physics=physics,
            obs=self._obs(physics),
            reward=reach + goal,
            metrics=metrics,
            info=dict(state.info, steps=state.info["steps"] + 1),
        )

    def expert_action(self, obs: jax.Array) -> jax.Array:
        """A PD controller toward the target from the observation ``[..., 6]`` -> ``[..., 2]``."""
        return jnp.clip(3.0 * obs[..., 4:6] - 0.8 * obs[..., 2:4], -1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class LinearConfig:
    observation_size: int = 39  # relocate's sizes by default
    action_size: int = 30
    horizon: int = 400
    decay: float = 0.99
    gain: float = 0.05
    success_radius: float = 0.3


class Linear:
    """A stable linear system s' = decay * s + gain * B a with reward -|s|^2.

    Its default sizes and horizon are relocate's, so the trainers' update cost can be measured
    at the real batch shapes with (nearly) free physics.
    """

    def __init__(self, cfg: LinearConfig | None = None, **overrides: Any):
        self.cfg = dataclasses.replace(cfg or LinearConfig(), **overrides)
        c = self.cfg
        if c.action_size > c.observation_size:
            raise ValueError(f"action_size ({c.action_size}) must be <= observation_size ({c.observation_size})")
        self.observation_size = c.observation_size
        self.action_size = c.action_size
        # Actions drive the first action_size state dimensions; the rest only decay.
        self._b = jnp.eye(c.observation_size, c.action_size)

    @property
    def horizon(self) -> int:
        return self.cfg.horizon

    def reset(self, key: jax.Array) -> State:
        s = jax.random.normal(key, (self.cfg.observation_size,))
        zero = jnp.zeros(())
        return State(physics=s, obs=s, reward=zero, done=zero, metrics={"success": zero}, info={})

    def step(self, state: State, action: jax.Array) -> State:
        c = self.cfg
        s = c.decay * state.physics + c.gain * self._b @ jnp.clip(action, -1.0, 1.0)
        norm2 = jnp.sum(s**2)
        success = (jnp.sqrt(norm2) < c.success_radius).astype(jnp.float32)
        return state.replace(physics=s, obs=s, reward=-norm2, metrics={"success": success})


ENVS = {"toy-pointmass": PointMass, "toy-linear": Linear}


def make(name: str, **overrides: Any) -> PointMass | Linear:
    """Builds toy env ``name`` (one of :data:`ENVS`), config fields as keywords."""
    if name not in ENVS:
        raise ValueError(f"unknown toy env {name!r}; toy envs: {sorted(ENVS)}")
    return ENVS[name](**overrides)


def expert_demos(
    env: PointMass, key: jax.Array, num_demos: int, noise: float = 0.0
) -> tuple[dict, jax.Array]:
    """Rolls out the scripted expert: a demo dict as the trainers take it.

    Args:
      env: a toy env with ``expert_action``.
      key: PRNG key (resets and action noise).
      num_demos: number of episodes of ``env.horizon`` steps.
      noise: std of Gaussian noise added to the executed (and recorded) actions.

    Returns:
      The demos (``observations [N, T, obs]``, ``actions [N, T, act]``, ``mask [N, T]`` of
      ones, ``rewards [N, T]``) and the final-step success ``[N]`` of each episode.
    """
    k_reset, k_noise = jax.random.split(key)
    state = jax.vmap(env.reset)(jax.random.split(k_reset, num_demos))

    def step(state, k):
        obs = state.obs
        action = env.expert_action(obs) + noise * jax.random.normal(k, (num_demos, env.action_size))
        action = jnp.clip(action, -1.0, 1.0)
        state = jax.vmap(env.step)(state, action)
        return state, (obs, action, state.reward)

    state, (obs, act, rew) = jax.lax.scan(step, state, jax.random.split(k_noise, env.horizon))
    demos = {
        "observations": jnp.swapaxes(obs, 0, 1),
        "actions": jnp.swapaxes(act, 0, 1),
        "mask": jnp.ones((num_demos, env.horizon)),
        "rewards": jnp.swapaxes(rew, 0, 1),
    }
    return demos, state.metrics["success"]
