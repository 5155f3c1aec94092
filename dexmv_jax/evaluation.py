"""Deterministic policy evaluation: success and task metrics at given steps of an episode."""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np


def make_evaluate(env, policy: Callable[[jax.Array], jax.Array], episodes: int,
                  steps: int | None = None, report_at: Sequence[int] = (),
                  with_state: bool = False) -> Callable:
    """Builds a jitted ``evaluate(key) -> metrics`` over ``episodes`` parallel episodes.

    Args:
      env: an env following ``envs.base``.
      policy: ``obs [B, obs] -> action [B, act]`` (deterministic).
      episodes: number of episodes, run as one vmapped batch.
      steps: episode length (defaults to ``env.horizon``).
      report_at: extra steps (1-based) at which ``success`` is also reported.
      with_state: also return the batched env state after the last step (for figures the
        metrics do not carry, such as where the object ended up).

    Returns:
      ``evaluate(key)`` giving ``{"success": [B], "return": [B], "success@<t>": [B], ...}``
      for the last step plus every metric of the last step; ``(metrics, state)`` with
      ``with_state``.
    """
    steps = int(steps or env.horizon)
    report_at = tuple(int(t) for t in report_at if 0 < t <= steps)

    @jax.jit
    def evaluate(key):
        state = jax.vmap(env.reset)(jax.random.split(key, episodes))

        def body(state, _):
            state = jax.vmap(env.step)(state, policy(state.obs))
            return state, (state.reward, state.metrics["success"])

        state, (rewards, success) = jax.lax.scan(body, state, None, length=steps)
        out = dict(state.metrics)
        out["return"] = rewards.sum(0)
        for t in report_at:
            out[f"success@{t}"] = success[t - 1]
        return (out, state) if with_state else out

    return evaluate


def summarize(metrics: dict) -> dict:
    """Means over episodes as plain floats."""
    return {k: float(np.mean(np.asarray(v))) for k, v in metrics.items()}
