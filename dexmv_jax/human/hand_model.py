"""A MANO-free kinematic hand: 21 keypoints and 16 MANO-style joint frames from 20 joint angles.

Geometry: the bone lengths of one real adult hand (``keypoints.BONE_LENGTHS_M``, from DexMV's
MANO fits) times a per-subject scale, laid out along anatomical rest directions of a flat hand.
Frames follow MANO's convention, as in DexMV's ``results_global`` files: in the flat rest pose
every joint frame has the wrist's orientation, and ``p_child = p_joint + R_joint @ o_child``
with a constant rest offset ``o_child``; the wrist axes are (proximal, dorsal, radial).

Joint angles ``[20]``, 4 per finger in the order thumb, index, middle, ring, little:

* index..little: MCP flexion, MCP abduction (toward the thumb > 0), PIP flexion, DIP flexion;
* thumb: CMC flexion, CMC abduction (toward the palm > 0), MCP flexion, IP flexion.

Flexion > 0 curls toward the palm. :data:`JOINT_LIMITS` bounds them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from dexmv_jax import rotations
from dexmv_jax.human import keypoints as kpmod

NUM_ANGLES = 20

ANGLE_NAMES: tuple[str, ...] = (
    "thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp_flex", "thumb_ip_flex",
    "index_mcp_flex", "index_mcp_abd", "index_pip_flex", "index_dip_flex",
    "middle_mcp_flex", "middle_mcp_abd", "middle_pip_flex", "middle_dip_flex",
    "ring_mcp_flex", "ring_mcp_abd", "ring_pip_flex", "ring_dip_flex",
    "little_mcp_flex", "little_mcp_abd", "little_pip_flex", "little_dip_flex",
)  # fmt: skip

# Lower/upper limits (rad), rows in ANGLE_NAMES order.
JOINT_LIMITS: np.ndarray = np.array(
    [
        [-0.5, 1.0], [-0.5, 1.2], [-0.3, 1.0], [-0.3, 1.4],
        [-0.3, 1.6], [-0.35, 0.35], [0.0, 1.9], [0.0, 1.4],
        [-0.3, 1.6], [-0.3, 0.3], [0.0, 1.9], [0.0, 1.4],
        [-0.3, 1.6], [-0.3, 0.3], [0.0, 1.9], [0.0, 1.4],
        [-0.3, 1.6], [-0.5, 0.3], [0.0, 1.9], [0.0, 1.4],
    ]
)  # fmt: skip
JOINT_LIMITS.setflags(write=False)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


# Rest (flat hand) directions in the wrist frame (x proximal, y dorsal, z radial).
# Wrist -> finger base (thumb CMC, index..little MCP).
_BASE_DIRS = np.stack(
    [
        _unit([-0.62, -0.44, 0.65]),
        _unit([-0.97, -0.06, 0.22]),
        _unit([-1.0, -0.02, -0.04]),
        _unit([-0.95, -0.05, -0.31]),
        _unit([-0.84, -0.12, -0.53]),
    ]
)
# Direction of the three distal bones of each finger in the flat hand.
_RAY_DIRS = np.stack(
    [
        _unit([-0.68, -0.10, 0.72]),
        _unit([-0.99, 0.0, 0.12]),
        _unit([-1.0, 0.0, 0.0]),
        _unit([-0.99, 0.0, -0.12]),
        _unit([-0.96, 0.0, -0.27]),
    ]
)


def _axis_moving(ray: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """Unit axis whose positive rotation moves ``ray`` toward ``toward`` (made orthogonal)."""
    m = _unit(toward - toward @ ray * ray)
    return _unit(np.cross(ray, m))  # (ray x m) x ray = m


def _finger_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axes ``[5, 3]`` in rest (wrist) coordinates: base flexion, base abduction, distal flexion.

    Fingers flex toward the palm (-y) and abduct toward the thumb (+z). The thumb's CMC flexes
    across the palm toward the little finger (-z) and abducts out of the palm plane toward the
    palm side (-y, opposition); its MCP and IP curl toward the palm and the little finger.
    """
    palmar = np.array([0.0, -1.0, 0.0])
    radial = np.array([0.0, 0.0, 1.0])
    base_flex, base_abd, distal = [], [], []
    for f in range(5):
        ray = _RAY_DIRS[f]
        if f == 0:
            base_flex.append(_axis_moving(ray, -radial))
            base_abd.append(_axis_moving(ray, palmar))
            distal.append(_axis_moving(ray, _unit([0.2, -0.55, -0.8])))
        else:
            base_flex.append(_axis_moving(ray, palmar))
            base_abd.append(_axis_moving(ray, radial))
            distal.append(base_flex[-1])
    return np.stack(base_flex), np.stack(base_abd), np.stack(distal)


BASE_FLEX_AXES, BASE_ABD_AXES, DISTAL_FLEX_AXES = _finger_axes()


@struct.dataclass
class HandShape:
    """Per-subject hand geometry.

    Attributes:
      bone_lengths: ``[..., 20]`` metres, in ``keypoints.BONES`` order.
    """

    bone_lengths: jax.Array

    @property
    def scale(self) -> jax.Array:
        """``[...]`` overall size relative to the reference hand."""
        return jnp.mean(self.bone_lengths / jnp.asarray(kpmod.BONE_LENGTHS_M, self.bone_lengths.dtype), -1)


def reference_shape() -> HandShape:
    """The reference adult hand of ``keypoints.BONE_LENGTHS_M``."""
    return HandShape(jnp.asarray(kpmod.BONE_LENGTHS_M, jnp.float32))


def sample_shape(key: jax.Array, scale_std: float = 0.07, finger_std: float = 0.03) -> HandShape:
    """A random subject: global scale ~ N(1, scale_std) (clipped to +-2.5 std) times a
    per-finger factor ~ N(1, finger_std), on the reference bone lengths."""
    k1, k2 = jax.random.split(key)
    s = 1.0 + scale_std * jnp.clip(jax.random.normal(k1, ()), -2.5, 2.5)
    f = 1.0 + finger_std * jnp.clip(jax.random.normal(k2, (5,)), -2.5, 2.5)
    lengths = jnp.asarray(kpmod.BONE_LENGTHS_M, jnp.float32) * s * jnp.repeat(f, 4)
    return HandShape(lengths)


def rest_offsets(shape: HandShape) -> jax.Array:
    """``[..., 21, 3]`` offset of every keypoint from its parent in the flat rest pose."""
    L = shape.bone_lengths.reshape(shape.bone_lengths.shape[:-1] + (5, 4))
    base = jnp.asarray(_BASE_DIRS, L.dtype) * L[..., 0:1]
    ray = jnp.asarray(_RAY_DIRS, L.dtype)
    rest = [base] + [ray * L[..., k : k + 1] for k in (1, 2, 3)]
    per_finger = jnp.stack(rest, axis=-2)  # [..., 5, 4, 3]
    flat = per_finger.reshape(per_finger.shape[:-3] + (20, 3))
    zero = jnp.zeros(flat.shape[:-2] + (1, 3), flat.dtype)
    return jnp.concatenate([zero, flat], axis=-2)


def clip_angles(angles: jax.Array) -> jax.Array:
    """Clips ``[..., 20]`` angles to :data:`JOINT_LIMITS`."""
    lim = jnp.asarray(JOINT_LIMITS, angles.dtype)
    return jnp.clip(angles, lim[:, 0], lim[:, 1])


def _axis_rotation(axis: np.ndarray, angle: jax.Array) -> jax.Array:
    """Rotation by ``angle`` about a fixed unit ``axis`` (Rodrigues with constant K)."""
    x, y, z = np.asarray(axis, float)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    K2 = K @ K
    eye = np.eye(3)
    return (
        jnp.asarray(eye, angle.dtype)
        + jnp.sin(angle) * jnp.asarray(K, angle.dtype)
        + (1.0 - jnp.cos(angle)) * jnp.asarray(K2, angle.dtype)
    )


def _finger_fk(wrist: jax.Array, offsets: jax.Array, angles: jax.Array, f: int):
    """One finger: 4 keypoints ``[4, 3]`` and 3 frames ``[3, 4, 4]`` (unbatched)."""
    R0 = wrist[:3, :3]
    p0 = wrist[:3, 3]
    a = angles[4 * f : 4 * f + 4]
    idx = kpmod.FINGER_KEYPOINTS[f]
    # Base joint: abduction then flexion, both about axes fixed in the rest frame.
    L_base = _axis_rotation(BASE_ABD_AXES[f], a[1]) @ _axis_rotation(BASE_FLEX_AXES[f], a[0])
    R_a = R0 @ L_base
    p_a = p0 + R0 @ offsets[idx[0]]
    R_b = R_a @ _axis_rotation(DISTAL_FLEX_AXES[f], a[2])
    p_b = p_a + R_a @ offsets[idx[1]]
    R_c = R_b @ _axis_rotation(DISTAL_FLEX_AXES[f], a[3])
    p_c = p_b + R_b @ offsets[idx[2]]
    p_d = p_c + R_c @ offsets[idx[3]]
    pts = jnp.stack([p_a, p_b, p_c, p_d])
    frames = rotations.se3(jnp.stack([R_a, R_b, R_c]), jnp.stack([p_a, p_b, p_c]))
    return pts, frames


def _fk_single(wrist: jax.Array, bone_lengths: jax.Array, angles: jax.Array):
    offsets = rest_offsets(HandShape(bone_lengths))
    pts, frames = [wrist[None, :3, 3]], [wrist[None]]
    for f in range(5):
        p, fr = _finger_fk(wrist, offsets, angles, f)
        pts.append(p)
        frames.append(fr)
    return jnp.concatenate(pts, 0), jnp.concatenate(frames, 0)


def forward_kinematics(
    wrist: jax.Array, angles: jax.Array, shape: HandShape | None = None
) -> tuple[jax.Array, jax.Array]:
    """Keypoints and joint frames of hands.

    Args:
      wrist: ``[..., 4, 4]`` wrist poses in the world.
      angles: ``[..., 20]`` joint angles (not clipped here; see :func:`clip_angles`).
      shape: hand geometry with bone lengths ``[..., 20]`` or ``[20]``; the reference hand if None.

    Returns:
      ``(keypoints [..., 21, 3], joint_frames [..., 16, 4, 4])``.
    """
    shape = reference_shape() if shape is None else shape
    batch = jnp.broadcast_shapes(wrist.shape[:-2], angles.shape[:-1], shape.bone_lengths.shape[:-1])
    W = jnp.broadcast_to(wrist, batch + (4, 4))
    A = jnp.broadcast_to(angles, batch + (NUM_ANGLES,))
    Lb = jnp.broadcast_to(shape.bone_lengths, batch + (20,))
    fn = _fk_single
    for _ in batch:
        fn = jax.vmap(fn)
    return fn(W, Lb, A)


# Hand-local point (wrist frame, unit scale) that faces the object in a power grasp: the palm
# surface just proximal of the middle finger's MCP, where objects rest in human grasps.
PALM_CENTER_LOCAL = np.array([-0.08, -0.018, 0.0])
# Palm surface points (wrist frame, unit scale) kept clear of objects and the table.
PALM_SURFACE_LOCAL = np.array(
    [[-0.03, -0.02, 0.0], [-0.06, -0.018, 0.025], [-0.06, -0.018, -0.03], [-0.08, -0.018, 0.0]]
)


def palm_center(wrist: jax.Array, shape: HandShape) -> jax.Array:
    """``[..., 3]`` world position of :data:`PALM_CENTER_LOCAL`."""
    p = jnp.asarray(PALM_CENTER_LOCAL, wrist.dtype) * shape.scale[..., None]
    return rotations.se3_apply(wrist, p)
