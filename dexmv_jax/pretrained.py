"""Policy files in DexMV's released format, as plain JAX functions.

DexMV's released files (``relocate-<object>.npz``, ``pour.npz``, ``place_inside.npz``) hold a
tanh MLP ``a = W2 tanh(W1 tanh(W0 obs + b0) + b1) + b2`` (W shaped (out, in)) and a
state-independent ``log_std``; inputs are DexMV's observations, outputs normalised actions.
Policies trained here are saved in the same format (plus ``env`` and ``config`` entries), so
one evaluator serves both.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def _num_layers(files) -> int:
    n = 0
    while f"W{n}" in files and f"b{n}" in files:
        n += 1
    return n


def load_dexmv_policy(path: str | Path) -> dict:
    """Loads a policy file into ``{"W0", "b0", ..., "log_std"}`` jnp arrays (validated)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no policy file at {path}")
    with np.load(path, allow_pickle=False) as d:
        n = _num_layers(d.files)
        if n < 1 or "log_std" not in d.files:
            raise ValueError(f"{path}: not a policy file (needs W0, b0, ..., log_std); has {d.files}")
        params = {k: jnp.asarray(d[k], jnp.float32) for k in d.files
                  if k == "log_std" or k[0] in "Wb" and k[1:].isdigit()}
    for i in range(n - 1):
        if params[f"W{i + 1}"].shape[1] != params[f"W{i}"].shape[0]:
            raise ValueError(f"{path}: layer shapes do not chain: "
                             f"{[params[f'W{j}'].shape for j in range(n)]}")
    return params


def read_policy_metadata(path: str | Path) -> dict:
    """``{"env": name, "config": json text}`` of a policy saved by :func:`save_policy` ({} if none)."""
    with np.load(path, allow_pickle=False) as d:
        return {k: str(d[k]) for k in ("env", "config") if k in d.files}


def mean_action(params: dict, obs: jax.Array) -> jax.Array:
    """``obs [..., n] -> action [..., act]`` (the deterministic policy DexMV evaluates)."""
    n = sum(1 for k in params if k.startswith("W"))
    h = obs
    for i in range(n - 1):
        h = jnp.tanh(h @ params[f"W{i}"].T + params[f"b{i}"])
    return h @ params[f"W{n - 1}"].T + params[f"b{n - 1}"]


def observation_size(params: dict) -> int:
    return int(params["W0"].shape[1])


def from_mlp(policy: dict) -> dict:
    """Our Gaussian MLP policy (``algos.networks.policy_init`` layout) -> the DexMV layout."""
    out = {}
    for i, layer in enumerate(policy["mlp"]):
        out[f"W{i}"] = jnp.asarray(layer["w"]).T
        out[f"b{i}"] = jnp.asarray(layer["b"])
    out["log_std"] = jnp.asarray(policy["log_std"])
    return out


def save_policy(path: str | Path, policy: dict, *, env: str = "", config_json: str = "") -> Path:
    """Writes our policy in DexMV's format (tanh hidden layers), with the env name and config."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(v) for k, v in from_mlp(policy).items()}
    np.savez(path, **arrays, env=np.asarray(env), config=np.asarray(config_json))
    return path
