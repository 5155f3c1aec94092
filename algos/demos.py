"""Robot demonstrations as the trainers take them.

The translation stage writes one ``.npz`` per dataset with

- ``observations`` ``[N, T, obs]``, ``actions`` ``[N, T, act]`` (normalised, [-1, 1]),
- ``mask`` ``[N, T]`` (1 = valid step; shorter demos are padded),
- optionally ``rewards`` ``[N, T]``, ``qpos`` ``[N, T, nq]`` and ``version``.

:func:`load_demos` validates such a file; :func:`as_demos` validates a dict already in memory;
:func:`flatten_demos` turns either into the valid (s, a) pairs and the consecutive
(s_t, s_t+1) pairs SOIL needs. Everything here is host-side numpy: the trainers embed the
flattened arrays in their compiled program.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np

REQUIRED = ("observations", "actions", "mask")
ARRAYS = REQUIRED + ("rewards", "qpos")  # the per-demo arrays, each [N, T, ...]


@dataclass(frozen=True)
class Demos:
    """Padded demonstrations (see the module docstring for the shapes)."""

    observations: np.ndarray
    actions: np.ndarray
    mask: np.ndarray
    rewards: np.ndarray | None = None
    qpos: np.ndarray | None = None
    version: int | None = None

    @property
    def num_demos(self) -> int:
        return int(self.observations.shape[0])

    @property
    def num_steps(self) -> int:
        """Valid steps over all demos."""
        return int(self.mask.sum())

    def first(self, k: int) -> "Demos":
        """The first ``k`` demos (every per-demo array cut to ``[k, T, ...]``)."""
        return replace(self, **{name: getattr(self, name)[:k] for name in ARRAYS
                                if getattr(self, name) is not None})


@dataclass(frozen=True)
class FlatDemos:
    """Valid demo samples, flattened over demos and time.

    Attributes:
      obs: ``[M, obs]`` states of the valid steps.
      actions: ``[M, act]`` their actions.
      pair_obs: ``[P, obs]`` s_t of the steps whose successor is valid too.
      pair_next_obs: ``[P, obs]`` s_t+1 of those steps.
    """

    obs: np.ndarray
    actions: np.ndarray
    pair_obs: np.ndarray
    pair_next_obs: np.ndarray


def _where(source: str) -> str:
    return f" in {source}" if source else ""


def as_demos(data: Demos | Mapping[str, Any], source: str = "") -> Demos:
    """Validates demos given as a :class:`Demos` or a mapping of arrays.

    Raises:
      ValueError: a key is missing, shapes disagree, the mask is not 0/1 or empty, or a valid
        step holds a NaN/inf.
    """
    if isinstance(data, Demos):
        data = {k: getattr(data, k) for k in ARRAYS + ("version",)}
    missing = [k for k in REQUIRED if k not in data or data[k] is None]
    if missing:
        have = sorted(k for k in data if data[k] is not None)
        raise ValueError(f"demos{_where(source)} lack {missing}; they have {have}, need {list(REQUIRED)}")
    obs = np.asarray(data["observations"], np.float32)
    act = np.asarray(data["actions"], np.float32)
    mask = np.asarray(data["mask"])
    if obs.ndim != 3 or act.ndim != 3:
        raise ValueError(
            f"demos{_where(source)}: observations must be [N, T, obs] and actions [N, T, act], "
            f"got {obs.shape} and {act.shape}"
        )
    if obs.shape[:2] != act.shape[:2] or mask.shape != obs.shape[:2]:
        raise ValueError(
            f"demos{_where(source)}: observations {obs.shape}, actions {act.shape} and mask "
            f"{mask.shape} must share [N, T]"
        )
    if not np.isin(mask, (0, 1)).all():
        raise ValueError(f"demos{_where(source)}: mask must hold only 0 and 1, got values {np.unique(mask)[:8]}")
    mask = mask.astype(bool)
    if not mask.any():
        raise ValueError(f"demos{_where(source)}: the mask marks no valid step")
    for name, arr in (("observations", obs), ("actions", act)):
        bad = ~np.isfinite(arr[mask]).all(axis=-1)
        if bad.any():
            n, t = np.argwhere(mask)[np.flatnonzero(bad)[0]]
            raise ValueError(
                f"demos{_where(source)}: {name} hold NaN/inf at {int(bad.sum())} valid steps "
                f"(first: demo {n}, step {t})"
            )
    rewards = data.get("rewards")
    if rewards is not None:
        rewards = np.asarray(rewards, np.float32)
        if rewards.shape != mask.shape:
            raise ValueError(f"demos{_where(source)}: rewards {rewards.shape} must be [N, T] = {mask.shape}")
    qpos = data.get("qpos")
    if qpos is not None:
        qpos = np.asarray(qpos, np.float32)
        if qpos.ndim != 3 or qpos.shape[:2] != mask.shape:
            raise ValueError(f"demos{_where(source)}: qpos {qpos.shape} must be [N, T, nq] with [N, T] = {mask.shape}")
    version = data.get("version")
    version = None if version is None else int(np.asarray(version))
    return Demos(obs, act, mask.astype(np.float32), rewards, qpos, version)


def load_demos(path: str | os.PathLike) -> Demos:
    """Reads and validates a demo ``.npz`` (see the module docstring)."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"demo file {path!r} does not exist")
    with np.load(path, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    return as_demos(data, source=path)


def save_demos(path: str | os.PathLike, demos: Demos | Mapping[str, Any]) -> None:
    """Writes demos in the format :func:`load_demos` reads (validated first)."""
    demos = as_demos(demos)
    arrays = {k: getattr(demos, k) for k in ARRAYS}
    arrays = {k: v for k, v in arrays.items() if v is not None}
    if demos.version is not None:
        arrays["version"] = np.asarray(demos.version)
    np.savez(path, **arrays)


def flatten_demos(demos: Demos | Mapping[str, Any]) -> FlatDemos:
    """The valid (s, a) pairs and the consecutive valid (s_t, s_t+1) pairs of ``demos``."""
    demos = as_demos(demos)
    mask = demos.mask.astype(bool)
    pairs = mask[:, :-1] & mask[:, 1:]
    return FlatDemos(
        obs=demos.observations[mask],
        actions=demos.actions[mask],
        pair_obs=demos.observations[:, :-1][pairs],
        pair_next_obs=demos.observations[:, 1:][pairs],
    )
