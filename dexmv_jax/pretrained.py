"""DexMV's released policies as plain JAX functions.

The released files (``relocate-<object>.npz``, ``pour.npz``, ``place_inside.npz``) hold a
32-32 tanh MLP ``a = W2 tanh(W1 tanh(W0 obs + b0) + b1) + b2`` (W shaped (out, in)) and a
state-independent ``log_std``; inputs are DexMV's observations, outputs normalised actions.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

_KEYS = ("W0", "b0", "W1", "b1", "W2", "b2", "log_std")


def load_dexmv_policy(path: str | Path) -> dict:
    """Loads a released DexMV policy into a dict of jnp arrays (validated)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no DexMV policy file at {path}")
    with np.load(path) as d:
        missing = [k for k in _KEYS if k not in d.files]
        if missing:
            raise ValueError(f"{path}: not a DexMV policy file, missing {missing}; has {d.files}")
        params = {k: jnp.asarray(d[k], jnp.float32) for k in _KEYS}
    for i in range(2):
        if params[f"W{i + 1}"].shape[1] != params[f"W{i}"].shape[0]:
            raise ValueError(f"{path}: layer shapes do not chain: "
                             f"{[params[f'W{j}'].shape for j in range(3)]}")
    return params


def mean_action(params: dict, obs: jax.Array) -> jax.Array:
    """``obs [..., n] -> action [..., 30]`` (the deterministic policy DexMV evaluates)."""
    h = jnp.tanh(obs @ params["W0"].T + params["b0"])
    h = jnp.tanh(h @ params["W1"].T + params["b1"])
    return h @ params["W2"].T + params["b2"]


def observation_size(params: dict) -> int:
    return int(params["W0"].shape[1])
