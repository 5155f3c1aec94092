"""Checkpoints of a :class:`algos.train.TrainState` (or any pytree of arrays) as ``.npz``.

The file holds every leaf under its tree path, plus a format version, the config as JSON and
the iteration count. Files are written to a temporary name and renamed, so a run killed while
saving leaves the previous checkpoint intact. PRNG key arrays are stored as their raw data.
"""

from __future__ import annotations

import json
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from dexmv_jax import config as config_lib

FORMAT_VERSION = 1
_META = ("__format_version__", "__config__", "__iteration__")


def config_json(cfg: Any) -> str:
    return "" if cfg is None else config_lib.to_json(cfg)


def _entries(tree: Any) -> list[tuple[str, Any]]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(path), leaf) for path, leaf in leaves]


def _is_key(x: Any) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def save(path: str | os.PathLike, state: Any, cfg: Any = None) -> None:
    """Writes ``state`` (a pytree of arrays, batched or not) and ``cfg`` to ``path``."""
    path = os.fspath(path)
    arrays: dict[str, np.ndarray] = {}
    for name, leaf in _entries(state):
        if name in _META:
            raise ValueError(f"tree path {name!r} collides with checkpoint metadata")
        arrays[name] = np.asarray(jax.random.key_data(leaf) if _is_key(leaf) else leaf)
    iteration = getattr(state, "iteration", -1)
    arrays["__format_version__"] = np.asarray(FORMAT_VERSION)
    arrays["__config__"] = np.asarray(config_json(cfg))
    arrays["__iteration__"] = np.asarray(iteration)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, path)


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """``{"format_version", "config" (JSON string), "iteration"}`` of a checkpoint."""
    with np.load(os.fspath(path), allow_pickle=False) as f:
        missing = [m for m in _META if m not in f.files]
        if missing:
            raise ValueError(f"{os.fspath(path)!r} is not a dexmv-jax checkpoint (lacks {missing})")
        return {
            "format_version": int(f["__format_version__"]),
            "config": str(f["__config__"]),
            "iteration": np.asarray(f["__iteration__"]),
        }


def load_config(path: str | os.PathLike, like_cfg: Any) -> Any:
    """The config stored in a checkpoint, rebuilt as the type of ``like_cfg``."""
    text = read_metadata(path)["config"]
    if not text:
        raise ValueError(f"checkpoint {os.fspath(path)!r} holds no config")
    return config_lib.from_dict(like_cfg, json.loads(text))


def load(path: str | os.PathLike, like: Any) -> Any:
    """Reads a checkpoint into the structure of ``like`` (arrays or ``jax.ShapeDtypeStruct``).

    Raises:
      ValueError: the format version is unknown, or a leaf is missing, extra, or differs in
        shape or dtype from ``like``.
    """
    path = os.fspath(path)
    meta = read_metadata(path)
    if meta["format_version"] != FORMAT_VERSION:
        raise ValueError(
            f"checkpoint {path!r} has format version {meta['format_version']}; this code reads "
            f"version {FORMAT_VERSION}"
        )
    leaves, treedef = jax.tree_util.tree_flatten_with_path(like)
    with np.load(path, allow_pickle=False) as f:
        stored = {k: f[k] for k in f.files if k not in _META}
    names = [jax.tree_util.keystr(p) for p, _ in leaves]
    missing = sorted(set(names) - set(stored))
    extra = sorted(set(stored) - set(names))
    if missing or extra:
        raise ValueError(
            f"checkpoint {path!r} does not match the expected state: missing {missing[:5]}, "
            f"unexpected {extra[:5]} (was it written by another algorithm or config?)"
        )
    out = []
    for name, (_, ref) in zip(names, leaves):
        value = stored[name]
        if _is_key(ref):
            impl = jax.random.key_impl(ref) if isinstance(ref, jax.Array) else None
            value = jax.random.wrap_key_data(value, impl=impl)
            ref_shape = ref.shape
        else:
            ref_shape = tuple(np.shape(ref))
            ref_dtype = np.dtype(ref.dtype) if hasattr(ref, "dtype") else np.asarray(ref).dtype
            if value.dtype != ref_dtype:
                raise ValueError(f"checkpoint {path!r}: {name} has dtype {value.dtype}, expected {ref_dtype}")
            value = jnp.asarray(value)
        if tuple(value.shape) != tuple(ref_shape):
            raise ValueError(
                f"checkpoint {path!r}: {name} has shape {tuple(value.shape)}, expected {tuple(ref_shape)}"
            )
        out.append(value)
    return jax.tree_util.tree_unflatten(treedef, out)
