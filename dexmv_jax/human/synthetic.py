"""Synthetic human demonstrations: scripted minimum-jerk hand-object motions, vmapped.

Each task is a sequence of keyframes (wrist pose + 20 hand angles) joined by minimum-jerk
segments (Flash & Hogan 1985, the profile of human reaching) with random durations:

* relocate (any of the five relocate objects): rest -> reach with pre-shape -> approach ->
  close the fingers onto the object -> lift -> carry to a random goal -> hold;
* pour: grasp the mug, lift, carry it over the container, tilt it (pronation), hold;
* place_inside: grasp the banana off-centre, lift, carry it over the mug while turning it
  upright (supination), lower it into the mug, release, retreat.

Grasps are closed against a primitive model of the object (``objects.GRASP_SHAPES``): each
finger curls along a flexion synergy until one of its phalanges touches the surface, then its
distal joints curl until the fingertip touches, so fingertips end on the surface and not in
it. The object stays at rest until the grasp has closed and then moves rigidly with the wrist
(and stays where it was let go).

Contact quality (fraction of 100 demos with at least two fingertips within 1 cm of the surface,
none inside it): mustard bottle, tomato soup can, mug (relocate and pour) 1.0, sugar box 0.96
(1.0 gripped from the side, ``SynthConfig.grasp``); the primitive grasps of the flat large
clamp (0.09) and the banana (0.0) keep the hand outside the object but mostly touch it with
phalanges, not fingertips.

World frame (the table frame, z up, table top z = 0): the hand starts near the robot's rest
palm (0, -0.2, 0.15), raised above tall objects (``START_CLEARANCE``), objects stand near the
origin, the hand comes from -y.

``generate(task, obj, n, key, noise=...)`` returns a batch of ``n`` demos; everything runs in one
jitted, vmapped program, deterministic in ``key``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from dexmv_jax import rotations
from dexmv_jax.human import data, hand_model, keypoints as kpmod, noise as noise_mod, objects

TASK_OBJECTS: dict[str, tuple[str, ...]] = {
    "relocate": objects.RELOCATE_OBJECTS,
    "pour": ("mug",),
    "place_inside": ("banana",),
}

# MANO-convention wrist rotations (columns: proximal, dorsal, radial) in the world frame.
# The robot's rest hand: fingers along +y, palm down, thumb toward -x.
R_PALM_DOWN = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# Side ("handshake") grasp as in DexMV's real relocate demo: fingers +y, palm facing -x, thumb up.
R_SIDE = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
# The side grasp the generator uses: the handshake turned palm-down and forward (rotation vector
# (33, -102.5, 29) deg in the world frame). The Adroit arm's rotation joints (+-0.75 rad each)
# cannot reach a handshake: retargeted, it holds ARRz at its limit in 87 % of the frames and
# the wrist joints at theirs, so the robot hand's grasp differs from the human one. This is the
# hand frame (wrist, index/middle/ring MCP) of DexMV's released mustard-bottle policy when it
# has lifted the bottle, averaged over 16 episodes; retargeted, it keeps every arm joint
# inside its range.
R_SIDE_TILT_DEG = (33.0, -102.5, 29.0)

# Angles [20] (hand_model.ANGLE_NAMES order).
_RELAXED = np.array([0.1, 0.3, 0.2, 0.2] + [0.25, 0.0, 0.35, 0.2] * 4)
_PRESHAPE = np.array([-0.1, 0.25, 0.05, 0.05] + [0.1, 0.0, 0.12, 0.05] * 4)
_OPEN = np.array([-0.4, 0.0, -0.2, -0.2] + [-0.25, 0.0, 0.0, 0.0] * 4)
_FIST = np.array([0.6, 1.1, 0.8, 1.1] + [1.45, 0.0, 1.8, 1.3] * 4)
_FIST_DISTAL = np.array([0.6, 1.1, 1.0, 1.4] + [1.45, 0.0, 1.9, 1.4] * 4)


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """Settings of the synthetic generator (shared by all tasks unless noted).

    Attributes:
      fps: frame rate of the demos (DexMV's capture rate is 25 Hz; 30 Hz is common too).
      object_scale: object scale relative to YCB_SIZE; None = the task's env scale
        (relocate 0.8, pour mug 1.0, place banana 0.8).
      speed: multiplies every segment's duration range's inverse (1 = human-like pace).
      hand_scale_std: per-subject global hand-size std (relative).
      finger_scale_std: per-finger length std (relative).
      start_jitter: half-range (m) of the hand's start position (see ``_start_pose``).
      palm_gap: clearance between the palm surface and the object at the grasp, m.
      joint_radius: finger half-thickness at the joints (contact clearance), m at scale 1.
      tip_radius: clearance of the fingertip keypoint from the surface at contact, m at scale 1.
      bisection_iters: iterations of each finger-closing bisection.
      place_mug_scale: scale of the static mug of the place task (DexMV trains with 1.5).
      grasp: ``"top"`` (palm down over the object) or ``"side"`` (the tilted handshake,
        ``R_SIDE_TILT_DEG``; the tall objects of :data:`SIDE_GRASP_OBJECTS` only).
    """

    fps: float = 25.0
    object_scale: float | None = None
    speed: float = 1.0
    hand_scale_std: float = 0.07
    finger_scale_std: float = 0.03
    start_jitter: float = 0.03
    palm_gap: float = 0.01
    joint_radius: float = 0.008
    tip_radius: float = 0.006
    bisection_iters: int = 12
    place_mug_scale: float = 1.5
    grasp: str = "top"

    def __post_init__(self):
        check_grasp(self.grasp)


def default_config() -> SynthConfig:
    return SynthConfig()


@struct.dataclass
class SyntheticInfo:
    """Ground truth of a generated batch (leading axis n).

    Attributes:
      clean_keypoints: ``[n, T, 21, 3]`` keypoints before noise.
      clean_object_pose: ``[n, T, 4, 4]`` object poses before noise.
      joint_angles: ``[n, T, 20]`` hand angles.
      bone_lengths: ``[n, 20]`` each subject's bone lengths.
      contact_frame: ``[n]`` first frame at which the grasp is closed (the object may move
        from the next frame on; it is at rest up to and including this frame).
      release_frame: ``[n]`` first frame after the object was let go (T if never).
      goal: ``[n, 3]`` where the object was taken (relocate goal, pour site, place spot).
      finger_clearance: ``[n, 5]`` distance of each fingertip from the object surface minus
        the tip radius at the grasp (~0 for fingers in contact).
      finger_contact: ``[n, 5]`` whether each finger touches the object in the grasp.
      length: ``[n]`` number of valid frames.
    """

    clean_keypoints: jax.Array
    clean_object_pose: jax.Array
    joint_angles: jax.Array
    bone_lengths: jax.Array
    contact_frame: jax.Array
    release_frame: jax.Array
    goal: jax.Array
    finger_clearance: jax.Array
    finger_contact: jax.Array
    length: jax.Array


# ---------------------------------------------------------------------------------------------
# Primitives
# ---------------------------------------------------------------------------------------------


def min_jerk(tau: jax.Array) -> jax.Array:
    """Minimum-jerk profile ``10 t^3 - 15 t^4 + 6 t^5`` of ``tau`` clipped to [0, 1]."""
    t = jnp.clip(tau, 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


@struct.dataclass
class ObjectParams:
    """An object as the generator sees it (traced, so one compiled program serves all objects).

    Attributes:
      size: ``[3]`` extents (scaled), m.
      rest_rotation: ``[3, 3]`` orientation on the table at the start.
      kind: ``[3]`` one-hot over ``objects.SHAPE_KINDS`` of the contact primitive.
      half_extents: ``[3]`` primitive half sizes (see ``objects.GraspShape``).
      rounding: ``[]`` box edge radius.
      center: ``[3]`` primitive offset in the object frame.
      side_grasp: ``[]`` 1 for a side grasp (``R_SIDE_TILT_DEG``), 0 for a top grasp.
    """

    size: jax.Array
    rest_rotation: jax.Array
    kind: jax.Array
    half_extents: jax.Array
    rounding: jax.Array
    center: jax.Array
    side_grasp: jax.Array


# Objects are gripped from the top by default; short and flat ones only can be (from the side
# the thumb would pass over their top). The tall bottle and box can also be gripped from the
# side, as in DexMV's real mustard demo, but their translated demos then rarely lift them: the
# palm and the little finger knock them over on the approach, and the fingers do not squeeze
# (BENCHMARKS.md, "validation gates").
GRASPS = ("top", "side")
SIDE_GRASP_OBJECTS = ("mustard_bottle", "sugar_box")


def check_grasp(grasp: str, label: str = "grasp") -> None:
    """Raises ValueError naming the valid grasps if ``grasp`` is not one (``label``: the
    setting's name in the caller's config)."""
    if grasp not in GRASPS:
        raise ValueError(f"unknown {label}={grasp!r}; valid: {list(GRASPS)}")


def object_params(name: str, scale: float, rest_rotation: np.ndarray | None = None,
                  grasp: str = "top") -> ObjectParams:
    """Parameters of object ``name`` at ``scale`` gripped with ``grasp`` (host-side)."""
    check_grasp(grasp)
    if grasp == "side" and name not in SIDE_GRASP_OBJECTS:
        raise ValueError(f"the side grasp is for the tall objects {list(SIDE_GRASP_OBJECTS)}, "
                         f"not {name!r} (its thumb would pass over the top); use grasp='top'")
    shape = objects.grasp_shape(name, scale)
    R = objects.rest_rotation(name) if rest_rotation is None else np.asarray(rest_rotation)
    kind = np.zeros(3, np.float32)
    kind[objects.SHAPE_KINDS.index(shape.kind)] = 1.0
    f = functools.partial(jnp.asarray, dtype=jnp.float32)
    return ObjectParams(
        size=f(np.asarray(objects.YCB_SIZE[name]) * scale),
        rest_rotation=f(R),
        kind=f(kind),
        half_extents=f(shape.half_extents),
        rounding=f(shape.rounding),
        center=f(shape.center),
        side_grasp=f(1.0 if grasp == "side" else 0.0),
    )


def shape_sdf(obj: ObjectParams, p: jax.Array) -> jax.Array:
    """Signed distance ``[...]`` of points ``p [..., 3]`` (object frame) to the object's primitive."""
    q = p - obj.center
    h = obj.half_extents
    # Rounded box.
    r = obj.rounding
    d = jnp.abs(q) - (h - r)
    box = jnp.sqrt(jnp.sum(jnp.maximum(d, 0.0) ** 2, -1) + 1e-12) + jnp.minimum(jnp.max(d, -1), 0.0) - r
    # Cylinder along z.
    radial = jnp.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + 1e-12) - h[0]
    axial = jnp.abs(q[..., 2]) - h[2]
    dc = jnp.stack([radial, axial], -1)
    cyl = jnp.minimum(jnp.max(dc, -1), 0.0) + jnp.sqrt(jnp.sum(jnp.maximum(dc, 0.0) ** 2, -1) + 1e-12)
    # Capsule along y.
    y = jnp.clip(q[..., 1], -h[1], h[1])
    cap = jnp.sqrt(q[..., 0] ** 2 + (q[..., 1] - y) ** 2 + q[..., 2] ** 2 + 1e-12) - h[0]
    return obj.kind[0] * box + obj.kind[1] * cyl + obj.kind[2] * cap


def world_sdf(obj: ObjectParams, pose: jax.Array, p: jax.Array) -> jax.Array:
    """Signed distance of world points ``p [..., 3]`` to the object at pose ``pose [4, 4]``."""
    return shape_sdf(obj, rotations.se3_apply(rotations.se3_inverse(pose), p))


def _bisect(free_fn, n: int, iters: int) -> jax.Array:
    """Largest ``c`` in [0, 1] (per entry, ``[n]``) with ``free_fn(c) >= 0``; assumes monotone.

    Returns 1 where even ``c = 1`` is free and 0 where ``c = 0`` already collides.
    """
    ones = jnp.ones((n,))
    free_hi = free_fn(ones) >= 0.0

    def body(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        ok = free_fn(mid) >= 0.0
        return jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)

    lo, _ = jax.lax.fori_loop(0, iters, body, (jnp.zeros((n,)), ones))
    return jnp.where(free_hi, 1.0, lo)


# Per finger: which angles curl in stage 1 (all four minus abduction) and stage 2 (distal).
_STAGE1 = np.zeros((5, 20))
_STAGE2 = np.zeros((5, 20))
for _f in range(5):
    _STAGE1[_f, 4 * _f : 4 * _f + 4] = 1.0
    _STAGE2[_f, 4 * _f + 2 : 4 * _f + 4] = 1.0
_STAGE1[1:, [5, 9, 13, 17]] = 0.0  # fingers keep their abduction
_STAGE1[0, 1] = 0.5  # the thumb opposes a little more while closing


def _finger_clearance(obj, obj_pose, kp, joint_r, tip_r, table: bool = True):
    """Clearances of the fingers of hand keypoints ``kp [21, 3]``.

    Returns:
      ``(free [5], tip [5])``: per finger the smallest (distance - radius) of its phalanges to
      the object or the table top, and its fingertip's distance to the object minus ``tip_r``.
    """
    idx = np.asarray(kpmod.FINGER_KEYPOINTS)  # [5, 4]
    pts = kp[idx[:, 1:]]  # [5, 3, 3] second joint .. tip
    mids = 0.5 * (kp[idx[:, 1:]] + kp[idx[:, :-1]])  # [5, 3, 3] bone midpoints
    allp = jnp.concatenate([pts, mids], axis=1)  # [5, 6, 3]
    radius = jnp.stack([joint_r, joint_r, tip_r, joint_r, joint_r, joint_r])
    d_obj = world_sdf(obj, obj_pose, allp) - radius
    free = jnp.min(jnp.minimum(d_obj, allp[..., 2] - radius) if table else d_obj, axis=1)
    tip = world_sdf(obj, obj_pose, kp[idx[:, 3]]) - tip_r
    return free, tip


def _hand_scale(bone_lengths):
    return jnp.mean(bone_lengths / jnp.asarray(kpmod.BONE_LENGTHS_M, bone_lengths.dtype))


def close_grasp(
    obj: ObjectParams,
    obj_pose: jax.Array,
    wrist: jax.Array,
    pre: jax.Array,
    bone_lengths: jax.Array,
    cfg: SynthConfig,
) -> tuple[jax.Array, jax.Array]:
    """Closes every finger from ``pre`` until it touches the object (or the table), unbatched.

    Stage 0 opens a finger from ``pre`` toward an open hand until it is clear of the object and
    the table; stage 1 curls all its joints along a flexion synergy until a phalanx touches;
    stage 2 curls only its two distal joints until the tip touches too.

    Returns:
      ``(open_angles [20], closed_angles [20], tip_clearance [5])``: the collision-free
      pre-shape and the closed grasp.
    """
    scale = _hand_scale(bone_lengths)
    jr, tr = cfg.joint_radius * scale, cfg.tip_radius * scale
    s1 = jnp.asarray(_STAGE1, pre.dtype)
    s2 = jnp.asarray(_STAGE2, pre.dtype)
    fist = jnp.asarray(_FIST, pre.dtype)
    fist2 = jnp.asarray(_FIST_DISTAL, pre.dtype)
    shape = hand_model.HandShape(bone_lengths)

    def clearance(a):
        kp, _ = hand_model.forward_kinematics(wrist, a, shape)
        return _finger_clearance(obj, obj_pose, kp, jr, tr)

    # Stage 0: open each finger only as far as needed to clear the object and the table.
    open_ = jnp.asarray(_OPEN, pre.dtype)

    def angles0(c):  # c [5]: 0 = fully open, 1 = the pre-shape
        return open_ + jnp.sum(c[:, None] * s1 * (pre - open_)[None], axis=0)

    start = angles0(_bisect(lambda c: clearance(angles0(c))[0], 5, cfg.bisection_iters))

    def angles1(c):  # c [5]
        return start + jnp.sum(c[:, None] * s1 * (fist - start)[None], axis=0)

    c1 = _bisect(lambda c: clearance(angles1(c))[0], 5, cfg.bisection_iters)
    a1 = angles1(c1)

    def angles2(c):
        return a1 + jnp.sum(c[:, None] * s2 * (fist2 - a1)[None], axis=0)

    c2 = _bisect(lambda c: clearance(angles2(c))[0], 5, cfg.bisection_iters)
    a2 = hand_model.clip_angles(angles2(c2))
    return start, a2, clearance(a2)[1]


def place_palm(
    obj: ObjectParams,
    obj_pose: jax.Array,
    R_wrist: jax.Array,
    aim: jax.Array,
    grasp_point: jax.Array,
    angles: jax.Array,
    bone_lengths: jax.Array,
    cfg: SynthConfig,
) -> jax.Array:
    """Wrist pose ``[4, 4]`` with orientation ``R_wrist`` whose palm faces ``aim`` closely.

    The palm's ``grasp_point`` (wrist frame, unit hand scale) goes on the line from ``aim``
    (a point inside the object) along the back-of-hand direction, at the nearest distance where
    the palm surface keeps ``cfg.palm_gap`` and the knuckles a joint radius from the object.
    Fingers are not considered here (:func:`close_grasp` opens them as needed). The hand is
    then raised until it is clear of the table.
    """
    scale = _hand_scale(bone_lengths)
    shape = hand_model.HandShape(bone_lengths)
    dorsal = R_wrist[:, 1]
    local = grasp_point * scale
    palm_pts = jnp.asarray(hand_model.PALM_SURFACE_LOCAL, R_wrist.dtype) * scale
    jr = cfg.joint_radius * scale
    reach = 0.3
    knuckle_idx = jnp.array([0, 1, 2, 5, 9, 13, 17])  # wrist, thumb CMC/MCP, finger MCPs
    table_idx = jnp.array([0, 1, 5, 9, 13, 17])  # the thumb MCP may hang lower; close_grasp opens it

    def wrist_at(d):
        return rotations.se3(R_wrist, aim + d * dorsal - R_wrist @ local)

    def free(c):  # c [1]: distance d = reach * (1 - c); free at large d
        W = wrist_at(reach * (1.0 - c[0]))
        kp, _ = hand_model.forward_kinematics(W, angles, shape)
        pp = rotations.se3_apply(W, palm_pts)
        palm = jnp.min(world_sdf(obj, obj_pose, pp) - cfg.palm_gap)
        base = jnp.min(world_sdf(obj, obj_pose, kp[knuckle_idx]) - jr)
        return jnp.minimum(palm, base)[None]

    c = _bisect(free, 1, 16)
    W = wrist_at(reach * (1.0 - c[0]))
    # Moving up never brings the hand closer to a resting object it faces from the side or top.
    kp, _ = hand_model.forward_kinematics(W, angles, shape)
    pp = rotations.se3_apply(W, palm_pts)
    low = jnp.minimum(jnp.min(kp[table_idx, 2]), jnp.min(pp[:, 2])) - jr
    return W.at[2, 3].add(jnp.maximum(-low, 0.0))


def _translate(T: jax.Array, d: jax.Array) -> jax.Array:
    return T.at[:3, 3].add(d)


def _rotate_about(T: jax.Array, R: jax.Array, pivot: jax.Array) -> jax.Array:
    """``T`` rotated by world rotation ``R`` about the world point ``pivot``."""
    return rotations.se3(R @ T[:3, :3], pivot + R @ (T[:3, 3] - pivot))


def _small_rotation(key, max_deg) -> jax.Array:
    w = jax.random.uniform(key, (3,), minval=-1.0, maxval=1.0) * np.deg2rad(max_deg)
    return rotations.so3_exp(w)


def _u(key, lo, hi, shape=()):
    return jax.random.uniform(key, shape, minval=lo, maxval=hi)


@struct.dataclass
class _Script:
    """Keyframes of one demo (unbatched)."""

    poses: jax.Array  # [K, 4, 4] wrist
    angles: jax.Array  # [K, 20]
    durations: jax.Array  # [K - 1] seconds
    attach: int = struct.field(pytree_node=False)  # keyframe index where the grasp has closed
    release: int = struct.field(pytree_node=False)  # keyframe index where the object is let go (-1 never)


def _timeline(script: _Script, fps: float, T: int):
    """Evaluates a script at ``T`` frames: wrist ``[T, 4, 4]``, angles ``[T, 20]``, mask ``[T]``."""
    t = jnp.arange(T) / fps
    ends = jnp.cumsum(script.durations)
    starts = ends - script.durations
    K = script.poses.shape[0]
    seg = jnp.clip(jnp.searchsorted(ends, t, side="right"), 0, K - 2)
    tau = (t - starts[seg]) / script.durations[seg]
    s = min_jerk(tau)
    W = rotations.se3_interpolate(script.poses[seg], script.poses[seg + 1], s)
    A = script.angles[seg] + s[:, None] * (script.angles[seg + 1] - script.angles[seg])
    # Past the end the last keyframe holds (padding).
    done = t > ends[-1]
    W = jnp.where(done[:, None, None], script.poses[-1], W)
    A = jnp.where(done[:, None], script.angles[-1], A)
    mask = (~done).astype(jnp.float32)
    key_times = jnp.concatenate([jnp.zeros((1,)), ends])
    return W, A, mask, key_times


def _object_track(script: _Script, W: jax.Array, obj0: jax.Array, key_times, fps, T):
    t = jnp.arange(T) / fps
    grasp = script.poses[script.attach]
    rel = rotations.se3_inverse(grasp) @ obj0
    held = W @ rel
    t_attach = key_times[script.attach]
    moving = t > t_attach
    if script.release >= 0:
        t_release = key_times[script.release]
        let_go = script.poses[script.release] @ rel
        pose = jnp.where((t >= t_release)[:, None, None], let_go, held)
        moving_pose = jnp.where(moving[:, None, None], pose, obj0)
        release_frame = jnp.ceil(t_release * fps - 1e-6).astype(jnp.int32)
    else:
        moving_pose = jnp.where(moving[:, None, None], held, obj0)
        release_frame = jnp.int32(T)
    # The last frame at rest: all frames with t <= t_attach.
    contact_frame = jnp.floor(t_attach * fps + 1e-6).astype(jnp.int32)
    return moving_pose, contact_frame, release_frame


def _dur(key, lo, hi, speed):
    return _u(key, lo, hi) / speed


# Seconds (low, high) of the phases every task starts with: idle, reach + pre-shape, approach,
# close, lift.
_GRASP_PHASES = ((0.2, 0.5), (0.8, 1.2), (0.4, 0.6), (0.3, 0.5), (0.4, 0.7))


def _grasp_durations(keys, speed) -> list:
    """Durations of :data:`_GRASP_PHASES`, one key each (``keys [5]``)."""
    return [_dur(k, lo, hi, speed) for k, (lo, hi) in zip(keys, _GRASP_PHASES)]


# ---------------------------------------------------------------------------------------------
# Task scripts (unbatched: one key -> one demo)
# ---------------------------------------------------------------------------------------------


# Height of the hand's start above the object's top (m). The relaxed robot fingers hang about
# 7 cm below the palm and reach past the human ones, so a start at the robot's rest height
# (z = 0.15) puts them into a tall object (sugar box 14 cm, mustard bottle 15 cm, soup can 8 cm)
# before the reach has begun: the replayed approach knocks it over.
START_CLEARANCE = 0.12


def _start_pose(key, cfg: SynthConfig, object_top: jax.Array | float = 0.0) -> jax.Array:
    """The hand at rest before the reach: palm down near (0, -0.2, 0.15), and at least
    :data:`START_CLEARANCE` above ``object_top`` (m)."""
    k1, k2 = jax.random.split(key)
    z = jnp.maximum(0.15, object_top + START_CLEARANCE)
    p = jnp.array([0.0, -0.2, 0.0]).at[2].set(z) + _u(k1, -cfg.start_jitter, cfg.start_jitter, (3,))
    R = _small_rotation(k2, 10.0) @ jnp.asarray(R_PALM_DOWN, jnp.float32)
    return rotations.se3(R, p)


def _grasp_rotation(key, side: jax.Array, pitch: jax.Array | float = 0.0) -> jax.Array:
    """Wrist rotation of the grasp: side (the tilted handshake) where ``side`` is 1, top where it
    is 0; ``pitch`` (rad) turns the top grasp's fingers further down (the forearm up)."""
    k1, k2, k3, k4, k5, k6 = jax.random.split(key, 6)
    # Side: approach azimuth (fingers turned away from the object, not into it), palm tilted a
    # little toward the table, fingers slightly down.
    side_R = (
        rotations.rot_z(_u(k1, -0.3, 0.0))
        @ rotations.rot_x(_u(k2, -0.15, 0.05))
        @ rotations.rot_y(_u(k3, -0.3, -0.05))
        @ rotations.axis_angle_to_mat(jnp.radians(jnp.asarray(R_SIDE_TILT_DEG, jnp.float32)))
        @ jnp.asarray(R_SIDE, jnp.float32)
    )
    # Top: palm down, fingers about level over the object.
    top_R = (
        rotations.rot_z(_u(k4, -0.25, 0.25))
        @ rotations.rot_x(-_u(k5, -0.05, 0.15) - pitch)
        @ rotations.rot_y(_u(k6, -0.15, 0.15))
        @ jnp.asarray(R_PALM_DOWN, jnp.float32)
    )
    return jnp.where(side > 0.5, side_R, top_R)


# The point of the hand (wrist frame, unit hand scale) that faces the object: just proximal
# of the knuckles, where a bottle or a can rests in a power grasp; for flat objects (lower than
# FLAT_HEIGHT) under the proximal phalanges, so the fingertips curl onto the far side.
GRASP_POINT = (-0.08, -0.018, 0.0)
GRASP_POINT_FLAT = (-0.1, -0.018, 0.0)
FLAT_HEIGHT = 0.045


def _grasp(key, obj: ObjectParams, obj0, bone_lengths, cfg, aim_offset=None, pitch=0.0):
    """Grasp keyframes: pre-grasp pose, grasp pose, pre-shape and closed angles, tip clearance."""
    k_rot, k_pre, k_h, k_back = jax.random.split(key, 4)
    side = obj.side_grasp > 0.5
    R = _grasp_rotation(k_rot, obj.side_grasp, pitch)
    height = obj.size[2]
    center = obj0[:3, 3]
    # Side grasps grip the body a bit above its middle, keeping the little finger off the table.
    z_side = jnp.clip(height * _u(k_h, 0.5, 0.62), 0.055, jnp.maximum(height - 0.02, 0.055))
    aim = jnp.where(side, center.at[2].set(z_side), center)
    if aim_offset is not None:
        aim = aim + aim_offset
    point = jnp.where(height < FLAT_HEIGHT, jnp.asarray(GRASP_POINT_FLAT), jnp.asarray(GRASP_POINT))
    jitter = _u(k_pre, -0.05, 0.05, (20,)) * jnp.asarray(_PRESHAPE != 0, jnp.float32)
    pre_angles = hand_model.clip_angles(jnp.asarray(_PRESHAPE, jnp.float32) + jitter)
    grasp = place_palm(obj, obj0, R, aim, point, pre_angles, bone_lengths, cfg)
    pre_angles, closed, tip_clear = close_grasp(obj, obj0, grasp, pre_angles, bone_lengths, cfg)
    # Pre-grasp: backed off toward the body (-y), away from the object and up. The tilted side
    # grasp's fingers point forward (+y), so backing off toward the body would sweep them
    # through the object on the approach: it comes in along the palm normal instead.
    d_back = _u(k_back, 0.06, 0.1)
    top_back = jnp.array([0.0, -1.0, 0.0]) * d_back + 0.04 * grasp[:3, 1]
    side_back = (d_back + 0.02) * grasp[:3, 1] + jnp.array([0.0, -0.02, 0.0])
    back = jnp.where(side, side_back, top_back) + jnp.array([0.0, 0.0, 0.03])
    pre = _translate(grasp, back)
    return pre, grasp, pre_angles, closed, tip_clear


def _relocate_script(key, obj: ObjectParams, cfg: SynthConfig, bone_lengths):
    ks = jax.random.split(key, 16)
    R0 = obj.rest_rotation
    obj_pos = jnp.array([-0.06 + _u(ks[0], -0.01, 0.01), _u(ks[1], -0.04, 0.04), 0.5 * obj.size[2]])
    obj0 = rotations.se3(R0, obj_pos)
    goal = jnp.array([_u(ks[2], -0.30, 0.10), _u(ks[3], -0.15, 0.15), _u(ks[4], 0.15, 0.25)])
    start = _start_pose(ks[5], cfg, obj.size[2])
    pre, grasp, pre_a, closed, tip_clear = _grasp(ks[6], obj, obj0, bone_lengths, cfg)
    lift = _translate(grasp, jnp.array([0.0, 0.0, _u(ks[7], 0.05, 0.09)]))
    obj_goal = rotations.se3(R0, goal)
    carry = obj_goal @ rotations.se3_inverse(obj0) @ grasp
    relaxed = jnp.asarray(_RELAXED, jnp.float32)
    poses = jnp.stack([start, start, pre, grasp, grasp, lift, carry, carry])
    angles = jnp.stack([relaxed, relaxed, pre_a, pre_a, closed, closed, closed, closed])
    sp = cfg.speed
    durations = jnp.stack(
        _grasp_durations(ks[8:13], sp) + [
            _dur(ks[13], 0.9, 1.4, sp),  # carry
            _dur(ks[14], 0.3, 0.6, sp),  # hold
        ]
    )
    return _Script(poses, angles, durations, attach=4, release=-1), obj0, goal, tip_clear


# DexMV's pour scene: tank centre and size, the mug's start; the pouring site is above the tank.
POUR_TANK_POS = (-0.08, -0.1, 0.0)
POUR_TANK_SIZE = (0.15, 0.15, 0.12)
POUR_MUG_POS = (0.14, -0.1)
# DexMV's place env turns the banana 90 deg about z (its long axis along world -x).
PLACE_BANANA_QUAT = (0.707, 0.0, 0.0, 0.707)


def _pour_script(key, obj: ObjectParams, cfg: SynthConfig, bone_lengths):
    ks = jax.random.split(key, 16)
    R0 = obj.rest_rotation
    offset = jnp.array([_u(ks[0], -0.06, 0.04), _u(ks[1], 0.0, 0.1)])
    obj_pos = jnp.array([POUR_MUG_POS[0] + offset[0], POUR_MUG_POS[1] + offset[1], 0.5 * obj.size[2]])
    obj0 = rotations.se3(R0, obj_pos)
    tank = np.asarray(POUR_TANK_POS)
    site = jnp.array([tank[0] + 0.05, tank[1], POUR_TANK_SIZE[2] + 0.12])
    site = site + _u(ks[2], -0.015, 0.015, (3,))
    start = _start_pose(ks[3], cfg, obj.size[2])
    pre, grasp, pre_a, closed, tip_clear = _grasp(ks[4], obj, obj0, bone_lengths, cfg)
    lift = _translate(grasp, jnp.array([0.0, 0.0, _u(ks[5], 0.06, 0.1)]))
    over = obj0.at[:3, 3].set(site)
    carry = over @ rotations.se3_inverse(obj0) @ grasp
    # Pronation about the hand's forward axis (+y): the mug's top turns toward -x, the tank.
    tilt = rotations.rot_y(-_u(ks[6], 1.3, 1.75))
    tilted = _rotate_about(carry, tilt, site)
    relaxed = jnp.asarray(_RELAXED, jnp.float32)
    poses = jnp.stack([start, start, pre, grasp, grasp, lift, carry, tilted, tilted])
    angles = jnp.stack([relaxed, relaxed, pre_a, pre_a, closed, closed, closed, closed, closed])
    sp = cfg.speed
    durations = jnp.stack(
        _grasp_durations(ks[7:12], sp) + [
            _dur(ks[12], 0.9, 1.3, sp),  # carry
            _dur(ks[13], 0.8, 1.2, sp),  # tilt
            _dur(ks[14], 0.4, 0.8, sp),  # pour
        ]
    )
    return _Script(poses, angles, durations, attach=4, release=-1), obj0, site, tip_clear


def _place_script(key, obj: ObjectParams, cfg: SynthConfig, bone_lengths):
    ks = jax.random.split(key, 20)
    R0 = obj.rest_rotation
    obj_pos = jnp.array([_u(ks[0], -0.05, 0.05), 0.1 + _u(ks[1], 0.0, 0.05), 0.5 * obj.size[2]])
    obj0 = rotations.se3(R0, obj_pos)
    mug_top = objects.YCB_SIZE["mug"][2] * cfg.place_mug_scale
    start = _start_pose(ks[2], cfg, obj.size[2])
    # Grip the end that stays up (world -x: supination turns it to +z), above the mug's rim.
    half_len = 0.5 * obj.size[1]
    aim_off = jnp.array([-0.55, 0.0, 0.0]) * half_len
    # Fingers pitched down ~25 deg, so the forearm rises over the mug behind the banana (a level
    # hand would put the robot's forearm through it; DexMV's place policy grasps this way too).
    pitch = _u(ks[18], 0.35, 0.55)
    pre, grasp, pre_a, closed, tip_clear = _grasp(ks[3], obj, obj0, bone_lengths, cfg, aim_offset=aim_off,
                                                  pitch=pitch)
    lift = _translate(grasp, jnp.array([0.0, 0.0, _u(ks[4], 0.08, 0.12)]))
    # Supination about the forward axis (+y) stands the banana up; carry it over the mug.
    turn = rotations.rot_y(np.pi / 2 + _u(ks[5], -0.15, 0.15))
    obj_lift = lift @ rotations.se3_inverse(grasp) @ obj0
    upright = turn @ obj_lift[:3, :3]
    spot = jnp.array([_u(ks[6], -0.01, 0.01), _u(ks[7], -0.01, 0.01), 0.0])
    above = rotations.se3(upright, spot.at[2].set(mug_top + half_len + 0.04))
    inside_z = mug_top - 0.6 * half_len + _u(ks[8], 0.0, 0.01)
    inside = rotations.se3(upright, spot.at[2].set(inside_z))
    rel = rotations.se3_inverse(obj0) @ grasp
    hand_above = above @ rel
    hand_inside = inside @ rel
    retreat = _translate(hand_inside, jnp.array([0.0, -0.03, 0.06]))
    relaxed = jnp.asarray(_RELAXED, jnp.float32)
    poses = jnp.stack([start, start, pre, grasp, grasp, lift, hand_above, hand_inside, hand_inside, retreat])
    angles = jnp.stack([relaxed, relaxed, pre_a, pre_a, closed, closed, closed, closed, pre_a, pre_a])
    sp = cfg.speed
    durations = jnp.stack(
        _grasp_durations(ks[9:14], sp) + [
            _dur(ks[14], 1.0, 1.4, sp),  # carry + turn upright
            _dur(ks[15], 0.6, 0.9, sp),  # lower into the mug
            _dur(ks[16], 0.3, 0.5, sp),  # release
            _dur(ks[17], 0.3, 0.5, sp),  # retreat
        ]
    )
    goal = spot.at[2].set(inside_z)
    return _Script(poses, angles, durations, attach=4, release=7), obj0, goal, tip_clear


_SCRIPTS = {"relocate": _relocate_script, "pour": _pour_script, "place_inside": _place_script}
# Longest possible script, seconds (sum of the duration upper bounds above).
_MAX_DURATION = {"relocate": 5.5, "pour": 6.3, "place_inside": 6.6}
_DEFAULT_SCALE = {"relocate": objects.RELOCATE_OBJECT_SCALE, "pour": 1.0, "place_inside": 0.8}


def num_frames(task: str, cfg: SynthConfig | None = None) -> int:
    """Padded length ``T`` of the demos of ``task``."""
    cfg = default_config() if cfg is None else cfg
    return int(math.ceil(_MAX_DURATION[task] / cfg.speed * cfg.fps)) + 1


def _check(task: str, obj: str) -> None:
    if task not in TASK_OBJECTS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {sorted(TASK_OBJECTS)}")
    objects.check_object(obj)
    if obj not in TASK_OBJECTS[task]:
        raise ValueError(f"task {task!r} has no object {obj!r}; valid: {list(TASK_OBJECTS[task])}")


@functools.partial(jax.jit, static_argnames=("task", "n", "cfg"))
def _generate_clean(key, obj: ObjectParams, task: str, n: int, cfg: SynthConfig):
    T = num_frames(task, cfg)
    script_fn = _SCRIPTS[task]

    def one(k):
        k_shape, k_script = jax.random.split(k)
        shape = hand_model.sample_shape(k_shape, cfg.hand_scale_std, cfg.finger_scale_std)
        script, obj0, goal, tip_clear = script_fn(k_script, obj, cfg, shape.bone_lengths)
        W, A, mask, key_times = _timeline(script, cfg.fps, T)
        kp, frames = hand_model.forward_kinematics(W, A, shape)
        obj_pose, contact, release = _object_track(script, W, obj0, key_times, cfg.fps, T)
        return kp, frames, obj_pose, mask, A, shape.bone_lengths, contact, release, goal, tip_clear

    kp, frames, obj_pose, mask, A, bl, contact, release, goal, tip_clear = jax.vmap(one)(
        jax.random.split(key, n)
    )
    info = SyntheticInfo(
        clean_keypoints=kp,
        clean_object_pose=obj_pose,
        joint_angles=A,
        bone_lengths=bl,
        contact_frame=contact,
        release_frame=release,
        goal=goal,
        finger_clearance=tip_clear,
        finger_contact=tip_clear < 0.003,
        length=data.valid_length(mask),
    )
    return kp, frames, obj_pose, mask, info


def generate_with_info(
    task: str,
    obj: str,
    n: int,
    key: jax.Array,
    noise: str | noise_mod.NoiseConfig | None = "2cam_post",
    cfg: SynthConfig | None = None,
) -> tuple[data.HumanDemo, SyntheticInfo]:
    """Generates ``n`` demos and their ground truth (see :func:`generate`)."""
    cfg = default_config() if cfg is None else cfg
    _check(task, obj)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    scale = _DEFAULT_SCALE[task] if cfg.object_scale is None else float(cfg.object_scale)
    rest = rotations.quat_to_mat(jnp.asarray(PLACE_BANANA_QUAT)) if task == "place_inside" else None
    params = object_params(obj, scale, None if rest is None else np.asarray(rest), cfg.grasp)
    k_clean, k_noise = jax.random.split(key)
    kp, frames, obj_pose, mask, info = _generate_clean(k_clean, params, task, int(n), cfg)
    demo = data.HumanDemo(
        keypoints=kp,
        mask=mask,
        object_pose=obj_pose,
        object_mask=mask,
        joint_frames=frames,
        camera_to_world=jnp.broadcast_to(jnp.eye(4, dtype=kp.dtype), (int(n), 4, 4)),
        fps=float(cfg.fps),
        task=task,
        object_name=obj,
        object_scale=scale,
        source="synthetic",
    )
    demo = noise_mod.add_noise(demo, k_noise, noise)
    return demo, info


def generate(
    task: str,
    obj: str,
    n: int,
    key: jax.Array,
    noise: str | noise_mod.NoiseConfig | None = "2cam_post",
    cfg: SynthConfig | None = None,
) -> data.HumanDemo:
    """Generates a batch of ``n`` synthetic human demos.

    Args:
      task: ``"relocate"``, ``"pour"`` or ``"place_inside"``.
      obj: the object (relocate: any of ``objects.RELOCATE_OBJECTS``; pour: mug; place: banana).
      n: number of demos.
      key: PRNG key; the same key gives the same demos.
      noise: pose-estimation noise: a preset name of ``noise.PRESETS`` (``"1cam"``,
        ``"1cam_post"``, ``"2cam"``, ``"2cam_post"``, ``"none"``), a ``NoiseConfig`` or None.
      cfg: generator settings (:func:`default_config` if None).

    Returns:
      A :class:`HumanDemo` batch ``[n, T, ...]`` in the world frame with joint frames and
      object poses; ``mask`` marks each demo's frames (and noise dropouts).
    """
    return generate_with_info(task, obj, n, key, noise, cfg)[0]
