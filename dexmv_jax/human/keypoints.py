"""21-keypoint hand conventions, geometry helpers and the keypoint-track loader.

Order (OpenPose/MediaPipe): 0 wrist; 1-4 thumb CMC, MCP, IP, tip; 5-8 index MCP, PIP, DIP, tip;
9-12 middle; 13-16 ring; 17-20 little.

The canonical wrist frame used across the project is MANO's (checked on DexMV's
``results_global`` files): x points from the fingers back to the wrist (proximal), y out of
the back of the hand (dorsal), z toward the thumb (radial); right-handed for a right hand.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from dexmv_jax import rotations
from dexmv_jax.human import data

PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)
# Bones as (parent, child), in the order of BONE_LENGTHS_M.
BONES: tuple[tuple[int, int], ...] = tuple((PARENTS[c], c) for c in range(1, 21))
FINGERTIPS: tuple[int, ...] = (4, 8, 12, 16, 20)
FINGER_NAMES: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
# Keypoints of each finger's chain, base first (the wrist is their common parent).
FINGER_KEYPOINTS: tuple[tuple[int, int, int, int], ...] = tuple(
    tuple(range(1 + 4 * f, 5 + 4 * f)) for f in range(5)
)
# Joint frame k of DexMV's results_global (16 MANO joints) sits at this keypoint.
FRAME_KEYPOINTS: tuple[int, ...] = (0, 1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15, 17, 18, 19)
# MANO's native joint order -> OpenPose order: keypoints_openpose = keypoints_mano[MANO_TO_OPENPOSE].
MANO_TO_OPENPOSE: tuple[int, ...] = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)

# One real adult hand, parent -> child, from DexMV's MANO fits (metres).
BONE_LENGTHS_M: np.ndarray = (
    np.array(
        [
            [37.4, 30.9, 27.3, 32.7],  # thumb: wrist-CMC, CMC-MCP, MCP-IP, IP-tip
            [88.1, 33.0, 22.4, 23.6],  # index: wrist-MCP, MCP-PIP, PIP-DIP, DIP-tip
            [92.7, 31.7, 23.5, 23.4],  # middle
            [84.3, 28.7, 25.3, 24.8],  # ring
            [80.4, 21.4, 19.2, 17.8],  # little
        ]
    ).reshape(-1)
    / 1000.0
)
BONE_LENGTHS_M.setflags(write=False)


def bone_lengths(keypoints: jax.Array) -> jax.Array:
    """``[..., 20]`` bone lengths (order of :data:`BONES`) of ``keypoints [..., 21, 3]``."""
    parents = jnp.array([p for p, _ in BONES])
    children = jnp.array([c for _, c in BONES])
    return jnp.linalg.norm(keypoints[..., children, :] - keypoints[..., parents, :], axis=-1)


def wrist_frame(keypoints: jax.Array) -> jax.Array:
    """Estimates the MANO-convention wrist rotation ``[..., 3, 3]`` from ``[..., 21, 3]`` keypoints.

    Forward is wrist -> middle MCP; the radial direction is little MCP -> index MCP made
    orthogonal to it; columns are (proximal, dorsal, radial). For a right hand.
    """
    fwd = rotations.normalize(keypoints[..., 9, :] - keypoints[..., 0, :])
    lat = keypoints[..., 5, :] - keypoints[..., 17, :]
    rad = rotations.normalize(lat - jnp.sum(lat * fwd, -1, keepdims=True) * fwd)
    dorsal = jnp.cross(fwd, rad)
    return jnp.stack([-fwd, dorsal, rad], axis=-1)


def wrist_pose(keypoints: jax.Array) -> jax.Array:
    """``[..., 4, 4]`` wrist pose: :func:`wrist_frame` at keypoint 0."""
    return rotations.se3(wrist_frame(keypoints), keypoints[..., 0, :])


def to_hand_local(keypoints: jax.Array) -> jax.Array:
    """Re-expresses keypoints ``[..., 21, 3]`` in their own wrist frame (wrist at the origin)."""
    R = wrist_frame(keypoints)
    return jnp.einsum("...ji,...kj->...ki", R, keypoints - keypoints[..., :1, :])


def chirality(keypoints: jax.Array) -> jax.Array:
    """``[...]`` > 0 for a right hand, < 0 for a left one.

    ``n = (index MCP - wrist) x (little MCP - wrist)`` is the palm normal pointing to the palm
    side of a right hand (to the back of a left one). Thumb MCP and the finger PIP joints lie on
    the palm side in every natural pose, so the sign of their mean offset along ``n`` tells the
    hands apart; a mirror image flips it.
    """
    w = keypoints[..., 0, :]
    n = jnp.cross(keypoints[..., 5, :] - w, keypoints[..., 17, :] - w)
    palm_side = jnp.mean(keypoints[..., (2, 6, 10, 14, 18), :], axis=-2) - w
    return jnp.sum(n * palm_side, axis=-1)


def mirror_hand(keypoints: jax.Array) -> jax.Array:
    """Mirrors hands ``[..., 21, 3]`` across their own sagittal plane (left <-> right).

    The plane contains the wrist, the forward direction and the palm normal; reflecting
    across it swaps thumb and little-finger sides and leaves the wrist and the middle
    finger's ray in place, so a left hand becomes a right hand at the same place.
    """
    fwd = rotations.normalize(keypoints[..., 9, :] - keypoints[..., 0, :])
    # For a left hand index->little flips, but the plane normal is the same line either way.
    lat = keypoints[..., 5, :] - keypoints[..., 17, :]
    n = rotations.normalize(lat - jnp.sum(lat * fwd, -1, keepdims=True) * fwd)
    rel = keypoints - keypoints[..., :1, :]
    d = jnp.sum(rel * n[..., None, :], axis=-1, keepdims=True)
    return keypoints - 2.0 * d * n[..., None, :]


def _as_track(source: Any) -> tuple[np.ndarray, np.ndarray, str]:
    """Reads a track into ``[T, 21, 3]`` float32 plus a ``[T]`` validity of detections."""
    origin = "array"
    if isinstance(source, (str, Path)):
        path = Path(source)
        origin = str(path)
        if not path.exists():
            raise FileNotFoundError(f"keypoint track {path} does not exist")
        if path.suffix == ".npy":
            source = np.load(path, allow_pickle=False)
        elif path.suffix in (".pkl", ".pickle"):
            with open(path, "rb") as f:
                source = pickle.load(f)
        else:
            raise ValueError(
                f"keypoint track {path}: unsupported file type {path.suffix!r}; valid: .pkl, .pickle, .npy"
            )
    if isinstance(source, np.ndarray) and source.dtype != object:
        arr = source
        if arr.ndim != 3 or arr.shape[1:] != (21, 3):
            raise ValueError(f"{origin}: a keypoint track must be [T, 21, 3], got shape {arr.shape}")
        present = np.ones(arr.shape[0], bool)
        return arr.astype(np.float32), present, origin
    if not isinstance(source, Sequence) and not isinstance(source, np.ndarray):
        raise ValueError(f"{origin}: expected a list of [21, 3] frames or a [T, 21, 3] array, got {type(source)}")
    frames = []
    present = []
    for i, fr in enumerate(source):
        if fr is None:  # detectors return nothing when they lose the hand
            frames.append(np.full((21, 3), np.nan, np.float32))
            present.append(False)
            continue
        a = np.asarray(fr, dtype=np.float32)
        if a.shape != (21, 3):
            raise ValueError(f"{origin}: frame {i} has shape {a.shape}, expected (21, 3)")
        frames.append(a)
        present.append(True)
    if not frames:
        raise ValueError(f"{origin}: the keypoint track is empty")
    return np.stack(frames), np.asarray(present), origin


def load_keypoint_track(
    source: Any,
    *,
    fps: float = 30.0,
    side: str = "right",
    on_nan: str = "mask",
    hand_local: bool = False,
) -> data.HumanDemo:
    """Loads a hand-detector keypoint track as a hand-only :class:`HumanDemo`.

    Args:
      source: a ``.pkl`` (list of ``[21, 3]`` arrays, ``None`` for lost frames), a ``.npy``
        ``[T, 21, 3]`` file, or such a list/array. Keypoints must already be in the 21-point
        OpenPose order (they are not reordered).
      fps: the track's frame rate, Hz.
      side: ``"right"`` or ``"left"``; left hands are mirrored into right hands.
      on_nan: ``"mask"`` marks frames with NaN/inf or no detection invalid (``mask = 0``, to be
        filled by ``clean.fill_missing``); ``"error"`` raises naming them.
      hand_local: re-express every frame in its own MANO-convention wrist frame.

    Returns:
      A demo with ``task="hand_only"``, no object, ``joint_frames=None``.
    """
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    if on_nan not in ("mask", "error"):
        raise ValueError(f"on_nan must be 'mask' or 'error', got {on_nan!r}")
    kp, present, origin = _as_track(source)
    finite = np.isfinite(kp).all(axis=(1, 2))
    bad = np.flatnonzero(~(finite & present))
    if bad.size and on_nan == "error":
        raise ValueError(
            f"{origin}: {bad.size} frames have no detection or non-finite values: {bad.tolist()[:50]}"
        )
    mask = (finite & present).astype(np.float32)
    kp = np.where(mask[:, None, None] > 0, kp, 0.0).astype(np.float32)
    kpj = jnp.asarray(kp)
    if side == "left":
        kpj = mirror_hand(kpj)
    if hand_local:
        kpj = to_hand_local(kpj)
    kpj = jnp.where(jnp.asarray(mask)[:, None, None] > 0, kpj, jnp.nan)
    return data.make_demo(
        kpj,
        fps=fps,
        task="hand_only",
        mask=mask,
        mirrored=side == "left",
        source="keypoints",
    )
