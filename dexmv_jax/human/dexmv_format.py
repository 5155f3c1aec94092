"""Loader for DexMV's released per-frame human pose files.

Layout (one file per frame, numbered from 1)::

    <dir>/hand_pose/joints_<i>.npy          (21, 3) keypoints, metres, hand-camera frame
    <dir>/hand_pose/results_global_<i>.npy  (16, 4, 4) global MANO joint frames, hand camera
    <dir>/object_pose/<i>.npy               pickled {YCB-Video id: (3, 4) [R|t]}, object camera

What the loader does, in order:

1. reads every frame, checking numbering, shapes, finiteness and object ids;
2. matches hand and object frames by number (the released example has one more object frame
   than hand frames; frames present on one side only are dropped and listed in the info);
3. maps object poses into the hand camera with ``inverse(hand_cam_to_object_cam)``;
4. re-orthonormalises the rotations (the raw object rotations are off by up to ~7e-3) and
   reports the raw error;
5. skips the first ``skip_first`` frames (badly estimated in DexMV's data);
6. maps everything to the table frame with ``camera_to_world`` (given, or estimated from the
   resting object by :func:`dexmv_jax.human.clean.estimate_table_frame`).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any, Literal

import jax.numpy as jnp
import numpy as np

from dexmv_jax import rotations
from dexmv_jax.human import clean, data, objects

# DexMV's hand camera -> object camera extrinsics for its released example
# (``examples/visualize_retargeting.py``).
HAND_CAM_TO_OBJECT_CAM: tuple[tuple[float, ...], ...] = (
    (-0.0178, -0.7087, -0.7053, 0.4976),
    (0.7386, 0.4662, -0.487, 0.3935),
    (0.6739, -0.5296, 0.5151, 0.3154),
    (0.0, 0.0, 0.0, 1.0),
)


@dataclasses.dataclass(frozen=True)
class DexMVLoadConfig:
    """Options of :func:`load_dexmv_dir`.

    Attributes:
      fps: capture rate (DexMV's code uses 25 Hz).
      task: the task the demo shows.
      object_name: which object to read when a frame holds several; None = the only one.
      skip_first: frames dropped at the start (DexMV skips 10 badly estimated ones).
      hand_cam_to_object_cam: 4x4 extrinsics between the two cameras (rows); None if hand
        and objects are already in one camera frame.
      camera_to_world: 4x4 hand-camera -> table transform (rows); None = estimate it.
      yaw: yaw choice of the estimated table frame (see ``clean.estimate_table_frame``).
      rest_frames: frames averaged for the object's rest pose in the estimate.
      origin_xy: where the resting object goes on the table.
      max_count_mismatch: largest allowed difference of hand and object frame counts.
      on_nan: ``"error"`` raises on non-finite values; ``"mask"`` marks those frames invalid.
    """

    fps: float = 25.0
    task: str = "relocate"
    object_name: str | None = None
    skip_first: int = 10
    hand_cam_to_object_cam: tuple[tuple[float, ...], ...] | None = HAND_CAM_TO_OBJECT_CAM
    camera_to_world: tuple[tuple[float, ...], ...] | None = None
    yaw: Literal["approach", "object"] = "approach"
    rest_frames: int = 5
    origin_xy: tuple[float, float] = (0.0, 0.0)
    max_count_mismatch: int = 1
    on_nan: Literal["error", "mask"] = "error"


def default_config() -> DexMVLoadConfig:
    return DexMVLoadConfig()


@dataclasses.dataclass(frozen=True)
class DexMVLoadInfo:
    """What :func:`load_dexmv_dir_with_info` found and did.

    Attributes:
      path: the directory.
      object_name, object_id: the object read.
      num_hand_files, num_object_files: frames on disk.
      frame_ids: ``[T]`` original frame number of each kept frame.
      dropped_hand_frames, dropped_object_frames: numbers present on one side only.
      skipped_frames: numbers dropped by ``skip_first``.
      missing_object_frames: numbers whose object file lacks the object (mask 0).
      nonfinite_frames: numbers with NaN/inf values (only with ``on_nan="mask"``).
      raw_rotation_error: max ``|R R^T - I|`` of the raw object rotations.
      raw_joint_frame_error: the same for the raw hand joint frames.
      camera_to_world: the hand-camera -> table transform applied.
      camera_to_world_estimated: True if it was estimated from the object's rest pose.
      alignment: how hand and object frames were matched, in words.
    """

    path: str
    object_name: str
    object_id: int
    num_hand_files: int
    num_object_files: int
    frame_ids: np.ndarray
    dropped_hand_frames: tuple[int, ...]
    dropped_object_frames: tuple[int, ...]
    skipped_frames: tuple[int, ...]
    missing_object_frames: tuple[int, ...]
    nonfinite_frames: tuple[int, ...]
    raw_rotation_error: float
    raw_joint_frame_error: float
    camera_to_world: np.ndarray
    camera_to_world_estimated: bool
    alignment: str


def _numbered(folder: Path, pattern: str) -> dict[int, Path]:
    rx = re.compile(pattern)
    out = {}
    for p in folder.iterdir():
        m = rx.fullmatch(p.name)
        if m:
            out[int(m.group(1))] = p
    return out


def _check_numbering(nums: dict[int, Path], what: str) -> list[int]:
    if not nums:
        raise FileNotFoundError(f"no {what} files found")
    ids = sorted(nums)
    if ids[0] != 1:
        raise ValueError(f"{what}: frame numbering must start at 1, found first frame {ids[0]}")
    missing = sorted(set(range(1, ids[-1] + 1)) - set(ids))
    if missing:
        raise ValueError(f"{what}: frames {missing[:50]} are missing (numbering must be contiguous)")
    return ids


def _load_array(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    try:
        a = np.load(path, allow_pickle=False)
    except Exception as e:  # a corrupt file: say which
        raise ValueError(f"{path}: cannot read as a .npy array ({e})") from e
    if a.shape != shape:
        raise ValueError(f"{path}: expected shape {shape}, got {a.shape}")
    return a.astype(np.float64)


def _load_object_dict(path: Path) -> dict[int, np.ndarray]:
    try:
        raw = np.load(path, allow_pickle=True)
    except Exception as e:
        raise ValueError(f"{path}: cannot read the object pose file ({e})") from e
    if isinstance(raw, np.ndarray) and raw.dtype == object and raw.shape == ():
        raw = raw.item()
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a pickled dict {{object id: 3x4 pose}}, got {type(raw)}")
    out = {}
    for k, v in raw.items():
        name = objects.object_from_id(k)  # raises on unknown ids
        v = np.asarray(v, dtype=np.float64)
        if v.shape == (4, 4):
            v = v[:3]
        if v.shape != (3, 4):
            raise ValueError(f"{path}: pose of object {k} ({name}) has shape {v.shape}, expected (3, 4)")
        out[int(k)] = v
    return out


def load_dexmv_dir_with_info(
    path: str | Path, cfg: DexMVLoadConfig | None = None
) -> tuple[data.HumanDemo, DexMVLoadInfo]:
    """Loads one DexMV sequence directory; returns the demo and what was done to it.

    Args:
      path: directory with ``hand_pose/`` and ``object_pose/``.
      cfg: options (:func:`default_config` if None).

    Returns:
      ``(demo, info)``: the demo in the table frame (``[T, ...]`` arrays, T = matched frames
      minus the skipped ones) and a :class:`DexMVLoadInfo`.
    """
    cfg = default_config() if cfg is None else cfg
    root = Path(path)
    if not root.is_dir():
        raise FileNotFoundError(f"DexMV sequence directory {root} does not exist")
    hand_dir, obj_dir = root / "hand_pose", root / "object_pose"
    for d in (hand_dir, obj_dir):
        if not d.is_dir():
            raise FileNotFoundError(f"{root}: missing sub-directory {d.name}/ (expected hand_pose/ and object_pose/)")

    joints = _numbered(hand_dir, r"joints_(\d+)\.npy")
    frames = _numbered(hand_dir, r"results_global_(\d+)\.npy")
    objs = _numbered(obj_dir, r"(\d+)\.npy")
    hand_ids = _check_numbering(joints, f"{hand_dir}/joints_<i>.npy")
    obj_ids = _check_numbering(objs, f"{obj_dir}/<i>.npy")
    has_frames = bool(frames)
    if has_frames and sorted(frames) != hand_ids:
        missing = sorted(set(hand_ids) - set(frames))
        extra = sorted(set(frames) - set(hand_ids))
        raise ValueError(
            f"{hand_dir}: results_global files do not match joints files "
            f"(missing for frames {missing[:20]}, extra {extra[:20]})"
        )
    if abs(len(hand_ids) - len(obj_ids)) > cfg.max_count_mismatch:
        raise ValueError(
            f"{root}: {len(hand_ids)} hand frames but {len(obj_ids)} object frames; more than "
            f"max_count_mismatch={cfg.max_count_mismatch} apart, so they cannot be matched by number"
        )
    common = sorted(set(hand_ids) & set(obj_ids))
    dropped_hand = tuple(sorted(set(hand_ids) - set(common)))
    dropped_obj = tuple(sorted(set(obj_ids) - set(common)))

    obj_dicts = {i: _load_object_dict(objs[i]) for i in common}
    ids_seen = sorted({k for d in obj_dicts.values() for k in d})
    if cfg.object_name is not None:
        object_name = objects.check_object(cfg.object_name)
        object_id = objects.OBJECT_IDS[object_name]
        if object_id not in ids_seen:
            raise ValueError(
                f"{obj_dir}: object {object_name} (id {object_id}) never appears; ids present: {ids_seen}"
            )
    else:
        if len(ids_seen) != 1:
            raise ValueError(
                f"{obj_dir}: {len(ids_seen)} objects present (ids {ids_seen}); set object_name to choose"
            )
        object_id = ids_seen[0]
        object_name = objects.object_from_id(object_id)

    kp = np.stack([_load_array(joints[i], (21, 3)) for i in common])
    jf = np.stack([_load_array(frames[i], (16, 4, 4)) for i in common]) if has_frames else None
    obj = np.tile(np.eye(4), (len(common), 1, 1))
    obj_mask = np.zeros(len(common), bool)
    for n, i in enumerate(common):
        if object_id in obj_dicts[i]:
            obj[n, :3] = obj_dicts[i][object_id]
            obj_mask[n] = True
    missing_obj = tuple(i for n, i in enumerate(common) if not obj_mask[n])

    finite = np.isfinite(kp).all(axis=(1, 2)) & np.isfinite(obj).all(axis=(1, 2))
    if jf is not None:
        finite &= np.isfinite(jf).all(axis=(1, 2, 3))
    nonfinite = tuple(i for n, i in enumerate(common) if not finite[n])
    if nonfinite and cfg.on_nan == "error":
        raise ValueError(f"{root}: non-finite values in frames {list(nonfinite)[:50]}")

    raw_R = obj[obj_mask & finite, :3, :3]
    raw_rot_err = float(np.max(np.asarray(rotations.orthonormality_error(jnp.asarray(raw_R))))) if len(raw_R) else 0.0
    raw_jf_err = 0.0
    if jf is not None and finite.any():
        raw_jf_err = float(np.max(np.asarray(rotations.orthonormality_error(jnp.asarray(jf[finite, :, :3, :3])))))

    obj = np.where(finite[:, None, None], obj, np.eye(4))
    obj = np.asarray(rotations.orthonormalize_pose(jnp.asarray(obj, jnp.float32)), np.float64)
    if cfg.hand_cam_to_object_cam is not None:
        H2O = np.asarray(cfg.hand_cam_to_object_cam, np.float64)
        if H2O.shape != (4, 4):
            raise ValueError(f"hand_cam_to_object_cam must be 4x4, got shape {H2O.shape}")
        # The published extrinsics are rounded to 4 digits; project before inverting so the
        # mapped rotations stay orthonormal.
        E = np.asarray(rotations.se3_inverse(rotations.orthonormalize_pose(jnp.asarray(H2O))), np.float64)
        obj = np.einsum("ij,tjk->tik", E, obj)
    if jf is not None:
        jf = np.where(finite[:, None, None, None], jf, np.eye(4))
        jf = np.asarray(rotations.orthonormalize_pose(jnp.asarray(jf, jnp.float32)))

    keep = np.array([i > cfg.skip_first for i in common])
    if not keep.any():
        raise ValueError(f"{root}: skip_first={cfg.skip_first} leaves no frames of {len(common)}")
    frame_ids = np.asarray(common)[keep]
    skipped = tuple(int(i) for i in np.asarray(common)[~keep])
    kp, obj, obj_mask, finite = kp[keep], obj[keep], obj_mask[keep], finite[keep]
    jf = None if jf is None else jf[keep]
    mask = finite.astype(np.float32)
    obj_mask = (obj_mask & finite).astype(np.float32)
    kp = np.where(finite[:, None, None], kp, np.nan)

    if cfg.camera_to_world is not None:
        T_cw = np.asarray(cfg.camera_to_world, np.float64)
        if T_cw.shape != (4, 4):
            raise ValueError(f"camera_to_world must be 4x4, got shape {T_cw.shape}")
        estimated = False
    else:
        ok = np.flatnonzero(obj_mask > 0)
        if ok.size == 0:
            raise ValueError(f"{root}: no object pose to estimate the table frame from; pass camera_to_world")
        # Use the first valid frames (the object rests there) and the wrist of the first one.
        T_cw = np.asarray(
            clean.estimate_table_frame(
                jnp.asarray(obj[ok], jnp.float32),
                jnp.asarray(kp[ok, 0], jnp.float32),
                object_name,
                rest_frames=cfg.rest_frames,
                yaw=cfg.yaw,
                origin_xy=cfg.origin_xy,
            ),
            np.float64,
        )
        estimated = True

    demo = data.make_demo(
        kp,
        fps=cfg.fps,
        task=cfg.task,
        mask=mask,
        object_pose=obj,
        object_mask=obj_mask,
        joint_frames=jf,
        object_name=object_name,
        source="dexmv",
    )
    demo = clean.transform(demo, jnp.asarray(T_cw, jnp.float32))

    parts = [f"hand and object frames matched by frame number ({len(common)} in common)"]
    if dropped_obj:
        parts.append(f"object frames {list(dropped_obj)} have no hand frame and were dropped")
    if dropped_hand:
        parts.append(f"hand frames {list(dropped_hand)} have no object frame and were dropped")
    info = DexMVLoadInfo(
        path=str(root),
        object_name=object_name,
        object_id=int(object_id),
        num_hand_files=len(hand_ids),
        num_object_files=len(obj_ids),
        frame_ids=frame_ids,
        dropped_hand_frames=dropped_hand,
        dropped_object_frames=dropped_obj,
        skipped_frames=skipped,
        missing_object_frames=missing_obj,
        nonfinite_frames=nonfinite,
        raw_rotation_error=raw_rot_err,
        raw_joint_frame_error=raw_jf_err,
        camera_to_world=T_cw,
        camera_to_world_estimated=estimated,
        alignment="; ".join(parts),
    )
    return demo, info


def load_dexmv_dir(path: str | Path, cfg: DexMVLoadConfig | None = None, **overrides: Any) -> data.HumanDemo:
    """Loads one DexMV sequence directory as a :class:`HumanDemo` in the table frame.

    Args:
      path: directory with ``hand_pose/`` and ``object_pose/``.
      cfg: options; keyword ``overrides`` replace single fields (``skip_first=0``).

    See :func:`load_dexmv_dir_with_info` for the report of what was matched, dropped and
    estimated.
    """
    cfg = default_config() if cfg is None else cfg
    if overrides:
        valid = {f.name for f in dataclasses.fields(cfg)}
        unknown = sorted(set(overrides) - valid)
        if unknown:
            raise TypeError(f"unknown DexMV load options {unknown}; valid: {sorted(valid)}")
        cfg = dataclasses.replace(cfg, **overrides)
    return load_dexmv_dir_with_info(path, cfg)[0]
