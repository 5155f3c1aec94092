"""Pose-estimation noise for synthetic demos, matched to the errors DexMV reports.

DexMV's paper reports hand MPJPE of about 42 / 36 / 37 / 33 mm for 1 camera / 1 camera +
post-processing / 2 cameras / 2 cameras + post-processing. The model here reproduces those
errors with the structure real estimators have:

* a hand-wide offset shared by all joints (the estimators' global translation error) plus a
  per-joint part, fingertips weighted up (they are occluded most);
* anisotropy: the error along the camera's viewing direction (depth) is ``depth_ratio`` times
  the lateral one (large for one camera, small once two views are fused);
* temporal correlation: every component is a stationary AR(1) process with time constant
  ``corr_time_s`` (post-processing smooths, so its errors are slower);
* occlusion dropouts: runs of frames where the detector loses the hand (``mask = 0``, NaN).

The scale is solved in closed form so the expected MPJPE equals ``mpjpe_mm``; the object pose
gets its own small correlated position and rotation error.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from dexmv_jax import rotations
from dexmv_jax.human import data, keypoints as kpmod


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    """One pose-estimation error setting.

    Attributes:
      mpjpe_mm: expected mean per-joint position error of the hand keypoints, mm.
      corr_time_s: time constant of the AR(1) error processes, s.
      global_fraction: share of the error variance common to all joints.
      depth_ratio: error std along the viewing direction over the lateral one.
      camera_dir: viewing direction of the (main) camera in the world frame.
      tip_weight: relative error std of fingertips (other joints 1, the wrist ``1/tip_weight``).
      dropout_rate: probability per frame that a dropout run starts.
      dropout_max_frames: longest dropout run (uniform in 1..max).
      frame_rot_deg: rotation error std of the joint frames, degrees.
      object_pos_mm: object position error std per axis, mm.
      object_rot_deg: object rotation error std, degrees.
    """

    mpjpe_mm: float = 33.0
    corr_time_s: float = 0.25
    global_fraction: float = 0.6
    depth_ratio: float = 1.2
    camera_dir: tuple[float, float, float] = (0.0, 0.8, -0.6)
    tip_weight: float = 1.3
    dropout_rate: float = 0.0
    dropout_max_frames: int = 4
    frame_rot_deg: float = 4.0
    object_pos_mm: float = 4.0
    object_rot_deg: float = 2.0


PRESETS: dict[str, NoiseConfig] = {
    "none": NoiseConfig(mpjpe_mm=0.0, frame_rot_deg=0.0, object_pos_mm=0.0, object_rot_deg=0.0),
    "1cam": NoiseConfig(mpjpe_mm=42.0, corr_time_s=0.1, depth_ratio=2.0, dropout_rate=0.02),
    "1cam_post": NoiseConfig(mpjpe_mm=36.0, corr_time_s=0.25, depth_ratio=2.0),
    "2cam": NoiseConfig(mpjpe_mm=37.0, corr_time_s=0.1, depth_ratio=1.2, dropout_rate=0.01),
    "2cam_post": NoiseConfig(mpjpe_mm=33.0, corr_time_s=0.25, depth_ratio=1.2),
}


def get_noise(noise: str | NoiseConfig | None) -> NoiseConfig:
    """A preset by name (keys of :data:`PRESETS`), a config as is, or no noise for None."""
    if noise is None:
        return PRESETS["none"]
    if isinstance(noise, NoiseConfig):
        return noise
    if noise not in PRESETS:
        raise ValueError(f"unknown noise setting {noise!r}; valid: {sorted(PRESETS)} or a NoiseConfig")
    return PRESETS[noise]


def _joint_weights(tip_weight: float) -> np.ndarray:
    w = np.ones(21)
    w[list(kpmod.FINGERTIPS)] = tip_weight
    w[0] = 1.0 / tip_weight
    return w


@functools.lru_cache(maxsize=32)
def _mean_norm_ellipsoid(depth_ratio: float) -> float:
    """E|x| for x ~ N(0, diag(1, 1, depth_ratio^2)) (numerical, fixed seed, cached)."""
    z = np.random.default_rng(0).standard_normal((400_000, 3))
    z[:, 2] *= depth_ratio
    return float(np.linalg.norm(z, axis=1).mean())


def error_scale(cfg: NoiseConfig) -> float:
    """Lateral per-axis std (m) that makes the expected MPJPE equal ``cfg.mpjpe_mm``."""
    if cfg.mpjpe_mm <= 0:
        return 0.0
    w = _joint_weights(cfg.tip_weight)
    g = cfg.global_fraction
    per_joint = np.sqrt(g + (1.0 - g) * w**2)
    return cfg.mpjpe_mm / 1000.0 / (_mean_norm_ellipsoid(cfg.depth_ratio) * per_joint.mean())


def _camera_basis(camera_dir) -> np.ndarray:
    """Rows: two lateral axes and the depth axis of the camera."""
    d = np.asarray(camera_dir, float)
    d = d / np.linalg.norm(d)
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = a - a @ d * d
    x /= np.linalg.norm(x)
    y = np.cross(d, x)
    return np.stack([x, y, d])


def ar1(key: jax.Array, shape: tuple[int, ...], num_frames: int, rho: float) -> jax.Array:
    """Stationary unit-variance AR(1) processes ``[T, *shape]`` with coefficient ``rho``."""
    k0, k1 = jax.random.split(key)
    x0 = jax.random.normal(k0, shape)
    eps = jax.random.normal(k1, (num_frames - 1,) + shape)
    c = jnp.sqrt(1.0 - rho * rho)

    def step(x, e):
        x = rho * x + c * e
        return x, x

    _, xs = jax.lax.scan(step, x0, eps)
    return jnp.concatenate([x0[None], xs], axis=0)


def dropout_mask(key: jax.Array, num_frames: int, rate, max_frames) -> jax.Array:
    """``[T]`` 1.0 where the detector sees the hand; runs of 1..max_frames zeros start at ``rate``."""
    k1, k2 = jax.random.split(key)
    start = jax.random.uniform(k1, (num_frames,)) < rate
    run = jax.random.randint(k2, (num_frames,), 1, jnp.maximum(max_frames, 1) + 1)
    t = jnp.arange(num_frames)
    # Frame t is dropped if some start s <= t has s + run[s] > t.
    covered = jnp.any(
        start[None, :] & (t[None, :] <= t[:, None]) & (t[None, :] + run[None, :] > t[:, None]), axis=1
    )
    return 1.0 - covered.astype(jnp.float32)


def _params(cfg: NoiseConfig, fps: float) -> dict[str, jax.Array]:
    """The numbers of a setting as arrays, so every setting runs in one compiled program."""
    rho = float(np.exp(-1.0 / (fps * cfg.corr_time_s))) if cfg.corr_time_s > 0 else 0.0
    f32 = functools.partial(jnp.asarray, dtype=jnp.float32)
    return {
        "rho": f32(rho),
        "sigma": f32(error_scale(cfg)),
        "basis": f32(_camera_basis(cfg.camera_dir)),  # rows x, y, depth
        "aniso": f32([1.0, 1.0, cfg.depth_ratio]),
        "weights": f32(_joint_weights(cfg.tip_weight)),
        "g": f32(cfg.global_fraction),
        "dropout_rate": f32(cfg.dropout_rate),
        "dropout_max": jnp.asarray(cfg.dropout_max_frames, jnp.int32),
        "frame_rot": f32(np.deg2rad(cfg.frame_rot_deg)),
        "object_pos": f32(cfg.object_pos_mm / 1000.0),
        "object_rot": f32(np.deg2rad(cfg.object_rot_deg)),
    }


def _noise_one(key, demo: data.HumanDemo, p: dict[str, jax.Array]) -> data.HumanDemo:
    T = demo.num_frames
    keys = jax.random.split(key, 6)
    rho = p["rho"]
    shared = ar1(keys[0], (1, 3), T, rho)
    local = ar1(keys[1], (21, 3), T, rho)
    g = p["g"]
    w = p["weights"]
    cam_err = p["sigma"] * (jnp.sqrt(g) * shared + jnp.sqrt(1.0 - g) * w[None, :, None] * local) * p["aniso"]
    err = cam_err @ p["basis"]  # camera axes -> world
    kp = demo.keypoints + err
    visible = dropout_mask(keys[2], T, p["dropout_rate"], p["dropout_max"])
    mask = demo.mask * visible
    out = demo.replace(keypoints=jnp.where(visible[:, None, None] > 0, kp, jnp.nan), mask=mask)
    if demo.joint_frames is not None:
        rot = ar1(keys[3], (3,), T, rho) * p["frame_rot"]
        R = rotations.so3_exp(rot)[:, None] @ demo.joint_frames[..., :3, :3]
        frames = rotations.se3(R, out.keypoints[:, kpmod.FRAME_KEYPOINTS, :])
        out = out.replace(joint_frames=frames)
    if demo.object_pose is not None:
        dp = ar1(keys[4], (3,), T, rho) * p["object_pos"]
        dr = ar1(keys[5], (3,), T, rho) * p["object_rot"]
        pose = demo.object_pose
        out = out.replace(
            object_pose=rotations.se3(rotations.so3_exp(dr) @ pose[:, :3, :3], pose[:, :3, 3] + dp)
        )
    return out


def add_noise(demo: data.HumanDemo, key: jax.Array, noise: str | NoiseConfig | None) -> data.HumanDemo:
    """Adds pose-estimation noise to a clean demo or batch (one key per demo is split off).

    Frames lost to dropouts get ``mask = 0`` and NaN keypoints, as a detector would leave them;
    ``clean.fill_missing`` restores them. Padding frames keep ``mask = 0``.
    """
    cfg = get_noise(noise)
    if cfg.mpjpe_mm <= 0 and cfg.object_pos_mm <= 0 and cfg.object_rot_deg <= 0 and cfg.frame_rot_deg <= 0:
        return demo
    batch = demo.batch_shape
    n = int(np.prod(batch)) if batch else 1
    keys = jax.random.split(key, n)
    keys = keys.reshape(batch + keys.shape[1:]) if batch else key
    return _add_noise_jit(keys, demo, _params(cfg, demo.fps))


@jax.jit
def _add_noise_jit(keys, demo: data.HumanDemo, p: dict[str, jax.Array]) -> data.HumanDemo:
    fn = _noise_one
    for _ in demo.batch_shape:
        fn = jax.vmap(fn, in_axes=(0, 0, None))
    return fn(keys, demo, p)


def mpjpe(estimate: jax.Array, reference: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Mean per-joint position error (same unit as the inputs) over valid frames.

    Args:
      estimate, reference: ``[..., T, 21, 3]``.
      mask: ``[..., T]`` frames to count (default all; frames with NaN are never counted).
    """
    err = jnp.linalg.norm(estimate - reference, axis=-1)  # [..., T, 21]
    ok = jnp.all(jnp.isfinite(err), axis=-1)
    if mask is not None:
        ok &= mask > 0
    err = jnp.where(ok[..., None], err, 0.0)
    return jnp.sum(err) / (jnp.sum(ok) * err.shape[-1])
