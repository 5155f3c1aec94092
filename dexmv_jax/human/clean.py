"""Cleaning of human demos: gap filling, low-pass filtering, frame alignment, stripping.

The kernels are pure ``jnp`` and jit/vmap over padded batches (any leading batch axes);
the entry points here check their inputs on the host first and raise clear errors (a gap
longer than allowed names its frames), then run the compiled kernel.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from dexmv_jax import filters, rotations
from dexmv_jax.human import data, keypoints, objects


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def _batched(fn, n_batch: int):
    for _ in range(n_batch):
        fn = jax.vmap(fn)
    return fn


def _frames_finite(demo: data.HumanDemo) -> jax.Array:
    """``[..., T]`` True where every hand value of the frame is finite."""
    ok = jnp.all(jnp.isfinite(demo.keypoints), axis=(-2, -1))
    if demo.joint_frames is not None:
        ok &= jnp.all(jnp.isfinite(demo.joint_frames), axis=(-3, -2, -1))
    return ok


def _object_finite(demo: data.HumanDemo) -> jax.Array:
    return jnp.all(jnp.isfinite(demo.object_pose), axis=(-2, -1))


# ---------------------------------------------------------------------------------------------
# Gap filling
# ---------------------------------------------------------------------------------------------


def nearest_valid_index(valid: jax.Array) -> jax.Array:
    """``[T]`` index of the nearest frame with ``valid`` (earlier one on ties) for ``valid [T]``.

    Frames after the last valid one map to it; all frames map to 0 when none is valid.
    """
    T = valid.shape[-1]
    t = jnp.arange(T)
    prev = jax.lax.cummax(jnp.where(valid, t, -1), axis=0)
    nxt = jax.lax.cummin(jnp.where(valid, t, T), axis=0, reverse=True)
    use_prev = (prev >= 0) & ((nxt >= T) | (t - prev <= nxt - t))
    idx = jnp.where(use_prev, prev, nxt)
    return jnp.clip(idx, 0, T - 1)


def _fill_seq(x: jax.Array, valid: jax.Array) -> jax.Array:
    idx = nearest_valid_index(valid)
    return jnp.take(x, idx, axis=0)


def gap_runs(valid: np.ndarray, length: int | None = None) -> list[tuple[int, int]]:
    """Runs ``(start, stop)`` of invalid frames before ``length`` (host-side, numpy)."""
    valid = np.asarray(valid, bool)
    n = valid.shape[0] if length is None else int(length)
    runs = []
    t = 0
    while t < n:
        if not valid[t]:
            s = t
            while t < n and not valid[t]:
                t += 1
            runs.append((s, t))
        else:
            t += 1
    return runs


def _check_gaps(valid: np.ndarray, length: np.ndarray, max_gap: int, what: str) -> None:
    valid = np.asarray(valid, bool).reshape(-1, valid.shape[-1])
    length = np.asarray(length).reshape(-1)
    problems = []
    for b in range(valid.shape[0]):
        if length[b] == 0:
            continue
        for s, e in gap_runs(valid[b], length[b]):
            if e - s > max_gap:
                where = f"demo {b}: " if valid.shape[0] > 1 else ""
                problems.append(f"{where}frames {s}-{e - 1} ({e - s} in a row)")
    if problems:
        raise ValueError(
            f"{what}: more than max_gap={max_gap} consecutive missing frames: "
            + "; ".join(problems[:20])
        )


@jax.jit
def _fill_kernel(demo: data.HumanDemo) -> data.HumanDemo:
    n_batch = demo.mask.ndim - 1
    length = data.valid_length(demo.mask)
    T = demo.num_frames
    t = jnp.arange(T)
    in_seq = t < length[..., None]
    hand_ok = (demo.mask > 0) & _frames_finite(demo)

    fill = _batched(_fill_seq, n_batch)
    kp = fill(demo.keypoints, hand_ok)
    jf = None if demo.joint_frames is None else fill(demo.joint_frames, hand_ok)
    new = demo.replace(keypoints=kp, joint_frames=jf, mask=in_seq.astype(jnp.float32))
    if demo.object_pose is not None:
        obj_ok = (demo.object_mask > 0) & _object_finite(demo)
        has_any = jnp.any(obj_ok & in_seq, axis=-1, keepdims=True)
        pose = fill(demo.object_pose, obj_ok)
        new = new.replace(
            object_pose=pose,
            object_mask=(in_seq & has_any).astype(jnp.float32),
        )
    return new


def fill_missing(
    demo: data.HumanDemo,
    max_gap: int = 30,
    *,
    object_max_gap: int | None = None,
) -> data.HumanDemo:
    """Fills invalid (mask 0) or non-finite frames from the nearest valid frame.

    The sequence ends at its last valid hand frame (later frames are padding and stay
    ``mask = 0``); every earlier frame, leading ones included, is filled and marked valid.
    Object poses are filled the same way from their own mask (before the first or after the
    last known pose they hold the nearest one; use :func:`strip_missing_object` first to cut
    those frames instead).

    Args:
      demo: one demo or a padded batch.
      max_gap: most consecutive missing hand frames allowed (DexMV skipped sequences with
        more than 30 missing frames).
      object_max_gap: the same for object poses (default ``max_gap``).

    Raises:
      ValueError: naming the frames of every run longer than allowed.
    """
    object_max_gap = max_gap if object_max_gap is None else object_max_gap
    hand_ok = np.asarray((demo.mask > 0) & _frames_finite(demo))
    length = np.asarray(data.valid_length(jnp.asarray(hand_ok, jnp.float32)))
    _check_gaps(hand_ok, length, max_gap, "hand keypoints")
    if demo.object_pose is not None:
        obj_ok = np.asarray((demo.object_mask > 0) & _object_finite(demo))
        # Only interior object gaps count; leading/trailing ones are for strip_missing_object.
        obj_ok_b = obj_ok.reshape(-1, obj_ok.shape[-1])
        first = np.argmax(obj_ok_b, axis=-1)
        last = np.asarray(data.valid_length(jnp.asarray(obj_ok_b, jnp.float32)))
        interior = obj_ok_b | (np.arange(obj_ok.shape[-1]) < first[:, None])
        _check_gaps(interior, np.minimum(last, length.reshape(-1)), object_max_gap, "object pose")
    # The kernel keys the sequence length on the mask, so fold non-finite frames into it first.
    return _fill_kernel(demo.replace(mask=jnp.asarray(hand_ok, jnp.float32)))


def longest_gap(valid: jax.Array) -> jax.Array:
    """``[...]`` longest run of False in ``valid [..., T]`` (jit-safe, for use inside programs)."""

    def one(v):
        def step(run, ok):
            run = jnp.where(ok, 0, run + 1)
            return run, run

        _, runs = jax.lax.scan(step, jnp.int32(0), v)
        return jnp.max(runs)

    return _batched(one, valid.ndim - 1)(valid)


# ---------------------------------------------------------------------------------------------
# Filtering
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SmoothConfig:
    """What :func:`smooth` filters and how.

    Attributes:
      position: filter for keypoints, joint-frame and object positions.
      rotation: filter for joint-frame and object rotations in so(3) (default: ``position``).
      hand: filter the hand.
      object: filter the object trajectory.
    """

    position: filters.FilterConfig = dataclasses.field(default_factory=filters.default_config)
    rotation: filters.FilterConfig | None = None
    hand: bool = True
    object: bool = True


def default_smooth_config() -> SmoothConfig:
    return SmoothConfig()


def dexmv_nominal_smooth_config() -> SmoothConfig:
    """DexMV's nominal filter (5 Hz at fs=100, causal) for positions and rotations."""
    return SmoothConfig(position=filters.dexmv_nominal())


@functools.partial(jax.jit, static_argnames=("cfg",))
def smooth(demo: data.HumanDemo, cfg: SmoothConfig = SmoothConfig()) -> data.HumanDemo:
    """Low-pass filters a demo (Butterworth; sampling rate = ``demo.fps`` unless set).

    Each sequence is filtered over its valid prefix only (padding is ignored and left as is).
    Run :func:`fill_missing` first: the filter needs gap-free data.

    Args:
      demo: one demo or a padded batch.
      cfg: what to filter and the filter settings.
    """
    n_batch = demo.mask.ndim - 1
    length = data.valid_length(demo.mask)
    rot_cfg = cfg.position if cfg.rotation is None else cfg.rotation
    fs = demo.fps

    def pos_f(x, L):
        return filters.lowpass(x, fs, cfg.position, length=L)

    def rot_f(R, L):
        return filters.lowpass_rotations(R, fs, rot_cfg, length=L)

    pos_b = _batched(pos_f, n_batch)
    rot_b = _batched(rot_f, n_batch)
    out = demo
    if cfg.hand:
        kp = pos_b(demo.keypoints, length)
        out = out.replace(keypoints=kp)
        if demo.joint_frames is not None:
            R = rot_b(demo.joint_frames[..., :3, :3], length)
            # Frame origins are keypoints; filtering them the same way keeps them equal.
            pos = kp[..., keypoints.FRAME_KEYPOINTS, :]
            out = out.replace(joint_frames=rotations.se3(R, pos))
    if cfg.object and demo.object_pose is not None:
        obj_len = data.valid_length(demo.object_mask * demo.mask)
        pos = pos_b(demo.object_pose[..., :3, 3], obj_len)
        R = rot_b(demo.object_pose[..., :3, :3], obj_len)
        out = out.replace(object_pose=rotations.se3(R, pos))
    return out


# ---------------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------------


@jax.jit
def transform(demo: data.HumanDemo, T: jax.Array) -> data.HumanDemo:
    """Applies a rigid transform ``T [..., 4, 4]`` (per demo) to everything in the demo.

    ``camera_to_world`` becomes ``T @ camera_to_world``, so it keeps describing the map from
    the raw camera data to the stored coordinates.
    """
    T = jnp.asarray(T, demo.keypoints.dtype)
    Tt = T[..., None, :, :]  # broadcast over time
    kp = rotations.se3_apply(Tt, demo.keypoints)
    out = demo.replace(keypoints=kp, camera_to_world=T @ demo.camera_to_world)
    if demo.joint_frames is not None:
        out = out.replace(joint_frames=Tt[..., None, :, :] @ demo.joint_frames)
    if demo.object_pose is not None:
        out = out.replace(object_pose=Tt @ demo.object_pose)
    return out


def estimate_table_frame(
    object_pose: jax.Array,
    wrist: jax.Array,
    object_name: str,
    *,
    object_scale: float = 1.0,
    rest_frames: int = 5,
    yaw: Literal["approach", "object"] = "approach",
    origin_xy: tuple[float, float] = (0.0, 0.0),
) -> jax.Array:
    """Camera -> table transform ``[4, 4]`` from an object resting upright on the table.

    No camera-to-table calibration ships with DexMV's data, so the table frame is rebuilt
    from the scene: in DexMV's tasks every object starts at rest with its z axis up, the
    object centre ``size_z / 2`` above the table top.

    * up (world z) = the object's z axis, averaged over the first ``rest_frames`` frames;
    * yaw: ``"approach"`` turns the horizontal wrist -> object direction of the first frame
      into +y (the robot reaches along +y from its base at y = -0.7); ``"object"`` gives the
      object exactly DexMV's rest orientation ``YCB_ORIENTATION``;
    * translation: the resting object's centre goes to ``(origin_xy, size_z / 2)``.

    Args:
      object_pose: ``[T, 4, 4]`` object poses in the camera frame (valid frames only).
      wrist: ``[T, 3]`` wrist positions in the same camera frame.
      object_name: which object (for its size and rest orientation).
      object_scale: the object's scale relative to YCB_SIZE (1 for a real object).
      rest_frames: frames averaged for the rest pose.
      yaw: how to fix the rotation about the vertical.
      origin_xy: where the resting object's centre goes in the table plane.
    """
    size = np.asarray(objects.YCB_SIZE[objects.check_object(object_name)]) * object_scale
    n = int(min(rest_frames, object_pose.shape[0]))
    if n < 1:
        raise ValueError("estimate_table_frame needs at least one object frame")
    R_rest = rotations.orthonormalize(jnp.mean(object_pose[:n, :3, :3], axis=0))
    p_rest = jnp.mean(object_pose[:n, :3, 3], axis=0)
    if yaw == "object":
        R_cw = jnp.asarray(objects.rest_rotation(object_name), R_rest.dtype) @ R_rest.T
    elif yaw == "approach":
        up = R_rest[:, 2]
        d = p_rest - wrist[0]
        d = d - jnp.dot(d, up) * up
        y_axis = rotations.normalize(d)
        x_axis = jnp.cross(y_axis, up)
        R_cw = jnp.stack([x_axis, y_axis, up], axis=0)  # rows: world axes in camera coords
    else:
        raise ValueError(f"yaw must be 'approach' or 'object', got {yaw!r}")
    target = jnp.array([origin_xy[0], origin_xy[1], 0.5 * size[2]], R_rest.dtype)
    t_cw = target - R_cw @ p_rest
    return rotations.se3(R_cw, t_cw)


# ---------------------------------------------------------------------------------------------
# Stripping
# ---------------------------------------------------------------------------------------------


@jax.jit
def strip_missing_object(demo: data.HumanDemo) -> data.HumanDemo:
    """Drops leading and trailing frames without an object pose (DexMV's first step).

    The number of frames stays ``T`` (jit-friendly): the kept frames move to the front, and the
    frames after them get ``mask = 0``. Use ``data.trim_padding`` to cut them from one demo.
    A demo without any object frame ends up with ``mask = 0`` everywhere.
    """
    if demo.object_pose is None:
        raise ValueError("strip_missing_object needs an object trajectory; this demo is hand-only")
    T = demo.num_frames
    t = jnp.arange(T)
    ok = (demo.object_mask > 0) & (demo.mask > 0)
    first = jnp.argmax(ok, axis=-1)
    stop = data.valid_length(ok.astype(jnp.float32))
    src = jnp.clip(first[..., None] + t, 0, T - 1)  # [..., T]
    keep = (first[..., None] + t) < stop[..., None]

    def take(x, extra):
        idx = src.reshape(src.shape + (1,) * extra)
        return jnp.take_along_axis(x, idx, axis=src.ndim - 1)

    new_mask = jnp.where(keep, take(demo.mask, 0), 0.0)
    return demo.replace(
        keypoints=take(demo.keypoints, 2),
        mask=new_mask,
        object_pose=take(demo.object_pose, 2),
        object_mask=jnp.where(keep, take(demo.object_mask, 0), 0.0),
        joint_frames=None if demo.joint_frames is None else take(demo.joint_frames, 3),
    )


hindsight_goal = data.hindsight_goal
