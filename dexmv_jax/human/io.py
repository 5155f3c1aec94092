"""The project's compact file format for human demos (``.npz``, one sequence or a whole batch).

A file holds the demo's arrays under their field names plus a JSON header ``__meta__`` with the
format name and version, the static fields and which optional arrays are present. Arrays keep
their dtype, so ``load(save(demo))`` reproduces the demo exactly. A batch ``[B, T, ...]`` is
one file (a data set); ``save_many``/``load_many`` keep a list of demos of different lengths.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import jax.numpy as jnp
import numpy as np

from dexmv_jax.human import data

FORMAT = "dexmv-jax/human-demo"
VERSION = 1
_ARRAYS = ("keypoints", "mask", "object_pose", "object_mask", "joint_frames", "camera_to_world")


def _payload(demo: data.HumanDemo, prefix: str = "") -> tuple[dict[str, np.ndarray], dict]:
    arrays = {}
    present = []
    for name in _ARRAYS:
        value = getattr(demo, name)
        if value is not None:
            arrays[prefix + name] = np.asarray(value)
            present.append(name)
    meta = {"static": data.static_fields(demo), "arrays": present}
    return arrays, meta


def save(path: str | Path, demo: data.HumanDemo) -> Path:
    """Writes one demo or a batch to ``path`` (``.npz`` is appended if missing)."""
    data.validate(demo)
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz")
    arrays, meta = _payload(demo)
    header = {"format": FORMAT, "version": VERSION, "kind": "demo", **meta}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, __meta__=np.array(json.dumps(header)), **arrays)
    return path


def _read_header(z, path: Path) -> dict:
    if "__meta__" not in z.files:
        raise ValueError(f"{path}: not a {FORMAT} file (no __meta__ header)")
    header = json.loads(str(z["__meta__"]))
    if header.get("format") != FORMAT:
        raise ValueError(f"{path}: format {header.get('format')!r} is not {FORMAT!r}")
    if header.get("version") != VERSION:
        raise ValueError(
            f"{path}: format version {header.get('version')} is not supported (this code reads {VERSION})"
        )
    return header


def _build(z, meta: dict, prefix: str = "") -> data.HumanDemo:
    kwargs = {name: None for name in _ARRAYS}
    for name in meta["arrays"]:
        kwargs[name] = jnp.asarray(z[prefix + name])
    static = dict(meta["static"])
    return data.validate(data.HumanDemo(**kwargs, **static))


def load(path: str | Path) -> data.HumanDemo:
    """Reads a file written by :func:`save`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"demo file {path} does not exist")
    with np.load(path, allow_pickle=False) as z:
        header = _read_header(z, path)
        if header.get("kind") != "demo":
            raise ValueError(f"{path}: holds {header.get('kind')!r}; use load_many for lists")
        return _build(z, header)


def save_many(path: str | Path, demos: Sequence[data.HumanDemo]) -> Path:
    """Writes a list of single demos (any lengths, any objects) to one file."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz")
    arrays, metas = {}, []
    for i, d in enumerate(demos):
        data.validate(d)
        a, m = _payload(d, prefix=f"{i}/")
        arrays.update(a)
        metas.append(m)
    header = {"format": FORMAT, "version": VERSION, "kind": "list", "demos": metas}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, __meta__=np.array(json.dumps(header)), **arrays)
    return path


def load_many(path: str | Path) -> list[data.HumanDemo]:
    """Reads a file written by :func:`save_many`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"demo file {path} does not exist")
    with np.load(path, allow_pickle=False) as z:
        header = _read_header(z, path)
        if header.get("kind") != "list":
            raise ValueError(f"{path}: holds {header.get('kind')!r}; use load for a demo or batch")
        return [_build(z, m, prefix=f"{i}/") for i, m in enumerate(header["demos"])]
