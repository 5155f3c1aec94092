"""The human-demonstration data model: one frozen pytree for one demo or a padded batch.

A :class:`HumanDemo` holds a hand trajectory (21 keypoints in the OpenPose/MediaPipe order,
metres), optionally the 16 global MANO-style joint frames, optionally an object pose
trajectory, per-frame validity masks and the camera-to-world transform that was applied.
Arrays have optional leading batch axes ``[..., T, ...]``; static fields (frame rate, names)
are shared by the whole batch. A batch pads shorter demos at the end with ``mask = 0``.

Frame semantics:
  * ``keypoints``, ``joint_frames`` and ``object_pose`` are in the world (table) frame once
    aligned (``camera_to_world`` records the transform applied to the raw camera data; it is
    the identity for data that came in world coordinates or in a hand-local frame).
  * ``joint_frames[..., k, :, :]`` is the global pose of MANO joint k (wrist, then thumb,
    index, middle, ring, little, 3 each); its translation is keypoint ``FRAME_KEYPOINTS[k]``.
  * A hand-only demo (keypoint tracks without an object) has ``object_pose = None``.
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from dexmv_jax.human import objects

NUM_KEYPOINTS = 21
NUM_JOINT_FRAMES = 16
TASKS = ("relocate", "pour", "place_inside", "hand_only")


@struct.dataclass
class HumanDemo:
    """A human hand(-object) demonstration, or a padded batch of them.

    Attributes:
      keypoints: ``[..., T, 21, 3]`` hand keypoints, metres, OpenPose order.
      mask: ``[..., T]`` 1.0 where the hand frame is valid (0 for missing or padding).
      object_pose: ``[..., T, 4, 4]`` object poses (DexMV's object frame), or None.
      object_mask: ``[..., T]`` 1.0 where the object pose is known, or None.
      joint_frames: ``[..., T, 16, 4, 4]`` global hand joint frames, or None.
      camera_to_world: ``[..., 4, 4]`` transform that was applied to the raw data.
      fps: frame rate, Hz.
      task: one of :data:`TASKS`.
      object_name: a name in ``objects.YCB_SIZE``, or None for hand-only demos.
      object_scale: scale of the object relative to DexMV's YCB_SIZE (1 for real objects).
      side: ``"right"``; left hands are mirrored into right hands on load.
      mirrored: True if the data came from a left hand and was mirrored.
      source: where the data came from (``"dexmv"``, ``"keypoints"``, ``"video"``, ``"synthetic"``).
    """

    keypoints: jax.Array
    mask: jax.Array
    object_pose: jax.Array | None = None
    object_mask: jax.Array | None = None
    joint_frames: jax.Array | None = None
    camera_to_world: jax.Array | None = None
    fps: float = struct.field(pytree_node=False, default=25.0)
    task: str = struct.field(pytree_node=False, default="relocate")
    object_name: str | None = struct.field(pytree_node=False, default=None)
    object_scale: float = struct.field(pytree_node=False, default=1.0)
    side: str = struct.field(pytree_node=False, default="right")
    mirrored: bool = struct.field(pytree_node=False, default=False)
    source: str = struct.field(pytree_node=False, default="unknown")

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading batch axes (``()`` for one demo)."""
        return tuple(self.mask.shape[:-1])

    @property
    def num_frames(self) -> int:
        """Padded number of frames ``T``."""
        return int(self.mask.shape[-1])

    @property
    def hand_only(self) -> bool:
        return self.object_pose is None

    @property
    def lengths(self) -> jax.Array:
        """``[...]`` index after the last valid frame (the unpadded length)."""
        return valid_length(self.mask)

    @property
    def wrist_pose(self) -> jax.Array | None:
        """``[..., T, 4, 4]`` wrist frames (``joint_frames[..., 0]``), or None."""
        return None if self.joint_frames is None else self.joint_frames[..., 0, :, :]

    @property
    def object_size(self) -> np.ndarray | None:
        """``[3]`` object extents in metres (YCB_SIZE times ``object_scale``)."""
        if self.object_name is None:
            return None
        return np.asarray(objects.YCB_SIZE[self.object_name]) * self.object_scale


def valid_length(mask: jax.Array) -> jax.Array:
    """``[...]`` one past the last frame with ``mask > 0`` (0 when none) of ``mask [..., T]``."""
    T = mask.shape[-1]
    t = jnp.arange(1, T + 1)
    return jnp.max(jnp.where(mask > 0, t, 0), axis=-1)


def validate(demo: HumanDemo) -> HumanDemo:
    """Checks shapes, names and static fields; raises ValueError saying what is wrong.

    Runs on the host (it reads shapes, not values), so it works on batches and under jit.
    """
    kp = demo.keypoints
    if kp.ndim < 3 or kp.shape[-2:] != (NUM_KEYPOINTS, 3):
        raise ValueError(f"keypoints must be [..., T, 21, 3], got shape {tuple(kp.shape)}")
    lead = tuple(kp.shape[:-2])
    if tuple(demo.mask.shape) != lead:
        raise ValueError(f"mask must be {lead} to match keypoints, got {tuple(demo.mask.shape)}")
    if demo.joint_frames is not None and tuple(demo.joint_frames.shape) != lead + (16, 4, 4):
        raise ValueError(
            f"joint_frames must be {lead + (16, 4, 4)}, got {tuple(demo.joint_frames.shape)}"
        )
    if (demo.object_pose is None) != (demo.object_mask is None):
        raise ValueError("object_pose and object_mask must both be given or both be None")
    if demo.object_pose is not None:
        if tuple(demo.object_pose.shape) != lead + (4, 4):
            raise ValueError(
                f"object_pose must be {lead + (4, 4)}, got {tuple(demo.object_pose.shape)}"
            )
        if tuple(demo.object_mask.shape) != lead:
            raise ValueError(
                f"object_mask must be {lead}, got {tuple(demo.object_mask.shape)}"
            )
        if demo.object_name is None:
            raise ValueError("a demo with an object pose needs object_name")
    if demo.object_name is not None:
        objects.check_object(demo.object_name)
    if demo.camera_to_world is not None and tuple(demo.camera_to_world.shape) != lead[:-1] + (4, 4):
        raise ValueError(
            f"camera_to_world must be {lead[:-1] + (4, 4)}, got {tuple(demo.camera_to_world.shape)}"
        )
    if demo.task not in TASKS:
        raise ValueError(f"unknown task {demo.task!r}; valid tasks: {list(TASKS)}")
    if demo.side != "right":
        raise ValueError(f"side must be 'right' (left hands are mirrored on load), got {demo.side!r}")
    if not (isinstance(demo.fps, (int, float)) and demo.fps > 0):
        raise ValueError(f"fps must be a positive number, got {demo.fps!r}")
    return demo


def make_demo(
    keypoints: Any,
    *,
    fps: float,
    task: str,
    mask: Any | None = None,
    object_pose: Any | None = None,
    object_mask: Any | None = None,
    joint_frames: Any | None = None,
    camera_to_world: Any | None = None,
    object_name: str | None = None,
    object_scale: float = 1.0,
    mirrored: bool = False,
    source: str = "unknown",
) -> HumanDemo:
    """Builds and validates a demo from array-likes (masks default to all-valid)."""
    kp = jnp.asarray(keypoints, jnp.float32)
    lead = kp.shape[:-2]
    mask = jnp.ones(lead, jnp.float32) if mask is None else jnp.asarray(mask, jnp.float32)
    if object_pose is not None:
        object_pose = jnp.asarray(object_pose, jnp.float32)
        object_mask = (
            jnp.ones(lead, jnp.float32) if object_mask is None else jnp.asarray(object_mask, jnp.float32)
        )
    if camera_to_world is None:
        camera_to_world = jnp.broadcast_to(jnp.eye(4, dtype=jnp.float32), lead[:-1] + (4, 4))
    demo = HumanDemo(
        keypoints=kp,
        mask=mask,
        object_pose=object_pose,
        object_mask=object_mask,
        joint_frames=None if joint_frames is None else jnp.asarray(joint_frames, jnp.float32),
        camera_to_world=jnp.asarray(camera_to_world, jnp.float32),
        fps=float(fps),
        task=task,
        object_name=object_name,
        object_scale=float(object_scale),
        mirrored=bool(mirrored),
        source=source,
    )
    return validate(demo)


_STATIC = ("fps", "task", "object_name", "object_scale", "side", "mirrored", "source")


def static_fields(demo: HumanDemo) -> dict[str, Any]:
    return {k: getattr(demo, k) for k in _STATIC}


def _pad_time(x: jax.Array | None, T: int, axis: int) -> jax.Array | None:
    """Pads along the time axis by holding the last frame (keeps poses valid rotations)."""
    if x is None:
        return None
    n = x.shape[axis]
    if n == T:
        return x
    if n > T:
        raise ValueError(f"cannot pad a sequence of {n} frames to {T}")
    last = jnp.take(x, jnp.array([n - 1]), axis=axis)
    reps = [1] * x.ndim
    reps[axis] = T - n
    return jnp.concatenate([x, jnp.tile(last, reps)], axis=axis)


def pad(demo: HumanDemo, num_frames: int) -> HumanDemo:
    """Pads one demo (no batch axes) to ``num_frames`` frames with ``mask = 0`` at the end."""
    if demo.batch_shape:
        raise ValueError(f"pad expects one demo, got batch shape {demo.batch_shape}")
    T = demo.num_frames
    if num_frames < T:
        raise ValueError(f"cannot pad a demo of {T} frames to {num_frames}")
    zeros = jnp.zeros((num_frames - T,), jnp.float32)
    return demo.replace(
        keypoints=_pad_time(demo.keypoints, num_frames, 0),
        mask=jnp.concatenate([demo.mask, zeros]),
        object_pose=_pad_time(demo.object_pose, num_frames, 0),
        object_mask=None if demo.object_mask is None else jnp.concatenate([demo.object_mask, zeros]),
        joint_frames=_pad_time(demo.joint_frames, num_frames, 0),
    )


def stack(demos: Sequence[HumanDemo], num_frames: int | None = None) -> HumanDemo:
    """Stacks single demos into a batch ``[B, T, ...]``, padding to the longest (or ``num_frames``).

    All demos must share the static fields (frame rate, task, object, ...) and the presence of
    optional fields, since one batch is processed by one compiled program.
    """
    if not demos:
        raise ValueError("stack needs at least one demo")
    ref = static_fields(demos[0])
    for i, d in enumerate(demos):
        if d.batch_shape:
            raise ValueError(f"stack expects single demos; demo {i} has batch shape {d.batch_shape}")
        s = static_fields(d)
        if s != ref:
            diff = {k: (ref[k], s[k]) for k in ref if ref[k] != s[k]}
            raise ValueError(f"demo {i} differs from demo 0 in static fields {diff}; batch alike demos")
        for name in ("object_pose", "joint_frames"):
            if (getattr(d, name) is None) != (getattr(demos[0], name) is None):
                raise ValueError(f"demo {i} and demo 0 differ in whether {name} is present")
    T = max(d.num_frames for d in demos) if num_frames is None else int(num_frames)
    padded = [pad(d, T) for d in demos]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *padded)


def unstack(batch: HumanDemo, trim: bool = True) -> list[HumanDemo]:
    """Splits a ``[B, ...]`` batch into single demos, cutting the padding if ``trim``."""
    if len(batch.batch_shape) != 1:
        raise ValueError(f"unstack expects one batch axis, got batch shape {batch.batch_shape}")
    out = []
    for i in range(batch.batch_shape[0]):
        d = jax.tree.map(lambda x: x[i], batch)
        out.append(trim_padding(d) if trim else d)
    return out


def index(batch: HumanDemo, i: int) -> HumanDemo:
    """Demo ``i`` of a batch (still padded)."""
    return jax.tree.map(lambda x: x[i], batch)


def slice_frames(demo: HumanDemo, start: int, stop: int) -> HumanDemo:
    """Frames ``[start, stop)`` of one demo or a batch (host-side, static bounds)."""

    def cut(x, extra):
        return x[(Ellipsis, slice(start, stop)) + (slice(None),) * extra]

    return demo.replace(
        keypoints=cut(demo.keypoints, 2),
        mask=cut(demo.mask, 0),
        object_pose=None if demo.object_pose is None else cut(demo.object_pose, 2),
        object_mask=None if demo.object_mask is None else cut(demo.object_mask, 0),
        joint_frames=None if demo.joint_frames is None else cut(demo.joint_frames, 3),
    )


def trim_padding(demo: HumanDemo) -> HumanDemo:
    """Cuts trailing frames with ``mask = 0`` from one demo (host-side)."""
    if demo.batch_shape:
        raise ValueError("trim_padding expects one demo; use unstack for a batch")
    n = int(valid_length(demo.mask))
    return slice_frames(demo, 0, n)


def hindsight_goal(demo: HumanDemo) -> jax.Array:
    """``[..., 3]`` object position at the last frame where hand and object are both valid.

    DexMV's relocate target is the demo's final object position ("hindsight goal").
    """
    if demo.object_pose is None:
        raise ValueError("hindsight_goal needs an object trajectory; this demo is hand-only")
    ok = (demo.mask > 0) & (demo.object_mask > 0)
    T = demo.num_frames
    last = jnp.max(jnp.where(ok, jnp.arange(T), 0), axis=-1)
    pos = demo.object_pose[..., :3, 3]
    return jnp.take_along_axis(pos, last[..., None, None], axis=-2)[..., 0, :]
