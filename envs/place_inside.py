"""Place inside: put a banana into a static mug (DexMV's ``MugPlaceObjectEnv``).

Defaults follow DexMV's training setup (reference section 1.7):

- Banana: YCB 011_banana at scale 0.8 (0.226 kg), free, condim 4, MuJoCo's default friction
  (1, 0.005, 0.0001) and solref; it starts at (0, 0.1) on the table, yawed 90 deg.
- Mug: DexMV's primitive mug (``objects.add_container_mug``) at scale 1.5, static, at the
  origin on the table, handle along +x.
- Reset: banana x ~ U(-0.15, 0.15) * rs, y ~ 0.1 + U(0, 0.1) * rs with rs = 1. Horizon 200.
- Observation, 43-d: ``[qpos[:30], palm - banana, palm - mug, banana - mug, banana quat]``.
- Hand: DexMV's ``adroit_placement.xml`` variant: forearm capsule (0.05, 0.06), no second palm
  box, and its hand collision class: ``priority=10``, ``solref=(0.02, 20)``,
  ``solimp=(0.9, 0.95, 0.001, 0.1, 2)``, ``margin=0.03``, ``gap=0.03`` (see below), plus the
  fixes all of DexMV's hand models share (:func:`envs.pour.dexmv_hand_fixes`).

**Contact margin and gap.** DexMV ran MuJoCo 2.0, which combines two geoms' margins and gaps
by their maximum, detects a contact when the distance is below the margin and makes it
active (exerting force) below ``margin - gap``: DexMV's margin = gap = 0.03 on the hand and
the mug detects contacts from 3 cm away and never pushes before touch. Its reward's
``contact`` is any detected contact, i.e. "a hand geom within 3 cm of the banana". MuJoCo
4.0.1 adds the two geoms' margins and gaps, detects below ``margin + gap`` and makes contacts
active below ``margin`` (measured: ``tests/test_envs_pour_place.py``). So the same XML
values push the banana and the table away from the hand 3 cm before touch (6 cm for the
mug). The equivalent MuJoCo-4 setting, the default here, is margin 0 and gap 0.03 on the hand
and on the mug: contacts are detected (and count for the reward) within 3 cm and active only
at touch. ``hand_margin=0.03 mug_margin=0.03`` reproduces the literal XML under MuJoCo 4.

MJX supports the priority, solref and solimp, but ignores ``gap``: on the ``mjx`` backend the
physics is the same (margin 0) but ``contact`` counts only touching contacts, so the reward's
contact terms switch on later than on ``native``.

``metrics["score"]`` is DexMV's inside score, the fraction of the banana's volume inside the
mug's inner cylinder (radius 0.045 * mug_scale, height 0.08 * mug_scale, centred at the mug
body), estimated from ``score_points`` points sampled uniformly inside the banana mesh once
at build time and moved with the banana's pose; ``success`` is ``score >= success_threshold``.

Fidelity (``python -m benchmarks.fidelity_pour_place``): DexMV's released place-inside policy
reaches a mean final score of 0.22 +- 0.03 over 100 episodes here (native; success 0.30). A
port of DexMV's env to MuJoCo 4.0.1 that kept the XML's margin = gap = 0.03 scored 0; the
same values here (``hand_margin=0.03 mug_margin=0.03``) score 0.0 too: contacts push 3 cm
before touch and the hand never lifts the banana.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from dexmv_jax import rotations
from envs import objects, scene
from envs import physics as physics_lib
from envs.adroit import AdroitTask
from envs.physics import PhysicsConfig, PhysicsState
from envs.pour import MUJOCO_DEFAULT_FRICTION, dexmv_hand_fixes

PLACE_FOREARM_CAPSULE = (0.05, 0.06)  # DexMV's adroit_placement.xml (radius, half length)
MUG_INNER_RADIUS = 0.045  # DexMV's inside-score cylinder at mug scale 1
MUG_INNER_HEIGHT = 0.08


@dataclasses.dataclass(frozen=True)
class PlaceReward:
    """DexMV's place-inside reward coefficients (reference section 1.7)."""

    reach: float = 0.1  # -reach * |palm - banana|
    grasp: float = 0.2  # bonus while touching
    grasp_lift: float = 2.0  # * lift while touching
    carry: float = 0.2  # bonus once lifted above the mug top, while touching
    palm_mug_xy: float = 0.5  # -palm_mug_xy * |palm_xy - mug_xy| (carrying)
    banana_mug_xy: float = 1.0  # -banana_mug_xy * |banana_xy - mug_xy| (carrying)
    align_radius: float = 0.05
    align: float = 0.5  # bonus for a carried banana within align_radius of the mug axis
    upright: float = 0.5  # * (pi/2 - vertical angle), with the align bonus and at release
    center_radius: float = 0.03
    center: float = 0.3  # bonus within center_radius (carrying)
    max_vertical_deg: float = 45.0  # the insertion terms need the banana this upright
    insert: float = 12.0  # * (max lift - lift): lowering into the mug
    open_bonus: float = 0.5  # low in the mug: bonus ...
    open_hand: float = 2.0  # ... + open_hand * (pi/2 - mean |finger joints|)
    release: float = 1.5  # released or low: bonus - release_xy * dxy + upright term
    release_xy: float = 1.0
    free: float = 1.2  # not touching: bonus + free_lift * lift
    free_lift: float = 2.0


@dataclasses.dataclass(frozen=True)
class PlaceConfig:
    """Place-inside task configuration (DexMV's values by default; see module docstring)."""

    object_scale: float = 0.8
    friction: tuple[float, float, float] = MUJOCO_DEFAULT_FRICTION
    collision: str = "primitives"  # "primitives" (5 capsules) | "hull": the banana's geometry
    object_margin: float = 0.0
    object_solref: tuple[float, float] = (0.02, 1.0)
    object_condim: int = 4
    mug_scale: float = 1.5
    mug_bottom: str = "boxes"  # "boxes" | "cylinder" (DexMV's; MuJoCo C only)
    mug_margin: float = 0.0  # MuJoCo-4 equivalent of DexMV's margin = gap = 0.03
    mug_gap: float = 0.03
    hand_priority: int = 10
    hand_solref: tuple[float, float] = (0.02, 20.0)
    hand_solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.1, 2.0)
    hand_margin: float = 0.0  # MuJoCo-4 equivalent of DexMV's margin = gap = 0.03
    hand_gap: float = 0.03
    large_force: bool = True  # False: arm rotation gain 250 instead of 500 (DexMV's option)
    init_xy: tuple[float, float] = (0.0, 0.1)  # banana start before the reset offset
    offset_low: tuple[float, float] = (-0.15, 0.0)
    offset_high: tuple[float, float] = (0.15, 0.1)
    randomness_scale: float = 1.0
    score_points: int = 1024
    horizon: int = 200
    success_threshold: float = 0.5
    reward: PlaceReward = PlaceReward()
    physics: PhysicsConfig = PhysicsConfig()


def default_config() -> PlaceConfig:
    return PlaceConfig()


def _place_hand(spec: mujoco.MjSpec, cfg: PlaceConfig) -> None:
    """DexMV's adroit_placement.xml hand (on top of ``scene.apply_dexmv_hand_edits``)."""
    dexmv_hand_fixes(spec)
    spec.geom("C_forearm1").size = np.array([*PLACE_FOREARM_CAPSULE, 0.0])
    for g in spec.geoms:
        if (g.name or "").startswith("C_"):
            g.priority = int(cfg.hand_priority)
            g.solref = np.asarray(cfg.hand_solref, float)
            g.solimp = np.asarray(cfg.hand_solimp, float)
            g.margin = float(cfg.hand_margin)
            g.gap = float(cfg.hand_gap)
    if not cfg.large_force:
        for name in ("A_ARRx", "A_ARRy", "A_ARRz"):
            act = spec.actuator(name)
            gain = np.array(act.gainprm)
            gain[0] = 250.0
            act.gainprm = gain


class PlaceInside(AdroitTask):
    """The place-inside task (see module docstring)."""

    def __init__(self, cfg: PlaceConfig):
        _validate(cfg)
        self.cfg = cfg
        self.info_banana = objects.object_info("banana")
        self.info_mug = objects.object_info("mug")
        dtype = physics_lib.float_dtype()
        self.mug_pos = jnp.asarray([0.0, 0.0, self.info_mug.size[2] / 2 * cfg.mug_scale], dtype)
        self.mug_top_z = float(self.info_mug.size[2] * cfg.mug_scale)  # body z + half height
        self.max_lift = self.mug_top_z + self.info_banana.size[1] * cfg.object_scale / 3
        self.half_thickness = 0.5 * self.info_banana.size[2]  # unscaled, as DexMV's reward
        self.inner_radius = MUG_INNER_RADIUS * cfg.mug_scale
        self.inner_half_height = MUG_INNER_HEIGHT * cfg.mug_scale / 2
        points = objects.sample_interior_points("banana", cfg.score_points,
                                                scale=cfg.object_scale, seed=0)
        self.score_points = jnp.asarray(points, dtype)  # [P, 3] in the banana frame
        super().__init__(cfg)
        m = self.mj_model
        self.banana_qpos = int(m.jnt_qposadr[m.joint("banana_joint").id])

    def build_spec(self) -> mujoco.MjSpec:
        cfg = self.cfg
        spec = scene.load_adroit_spec()
        scene.apply_dexmv_hand_edits(spec, variant="place")
        _place_hand(spec, cfg)
        z0 = self.info_banana.size[2] / 2 * cfg.object_scale
        h = math.sqrt(0.5)
        objects.add_object(spec, "banana", scale=cfg.object_scale, friction=cfg.friction,
                           collision=cfg.collision, body_name="banana",
                           pos=(cfg.init_xy[0], cfg.init_xy[1], z0), quat=(h, 0.0, 0.0, h),
                           solref=cfg.object_solref, condim=cfg.object_condim,
                           margin=cfg.object_margin)
        objects.add_container_mug(spec, scale=cfg.mug_scale, body_name="mug",
                                  pos=tuple(float(x) for x in self.mug_pos),
                                  margin=cfg.mug_margin, gap=cfg.mug_gap, bottom=cfg.mug_bottom)
        # A visual marker of the inside-score cylinder, on a mocap body (the native backend
        # needs at least one); the score itself uses the static mug position.
        marker = spec.worldbody.add_body()
        marker.name = "inside_region"
        marker.mocap = True
        marker.pos = np.asarray(self.mug_pos, float)
        g = marker.add_geom()
        g.name = "inside_region_visual"
        g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        g.size = np.array([self.inner_radius, self.inner_half_height, 0.0])
        g.contype = g.conaffinity = 0
        g.group = 1
        g.density = 0.0
        g.rgba = np.array([0.0, 1.0, 0.0, 0.1])
        self.sensors = scene.add_sensors(spec, [
            ("palm", "site_pos", scene.PALM_SITE),
            ("obj_pos", "body_pos", "banana"),
            ("obj_quat", "body_quat", "banana"),
            ("contact", "contact", (scene.HAND_ROOT_BODY, "banana")),
        ])
        return spec

    def sample_init(self, key: jax.Array):
        cfg = self.cfg
        offset = jax.random.uniform(key, (2,), minval=jnp.asarray(cfg.offset_low),
                                    maxval=jnp.asarray(cfg.offset_high)) * cfg.randomness_scale
        qpos = self._init.qpos
        xy = jnp.asarray(cfg.init_xy) + offset
        qpos = qpos.at[self.banana_qpos:self.banana_qpos + 2].set(xy.astype(qpos.dtype))
        return qpos, jnp.zeros(self.mj_model.nv), self._init.mocap_pos

    # ----- task logic (pure JAX, both backends) ------------------------------------------
    def _points(self, phys: PhysicsState):
        palm = self.sensors.get(phys.sensordata, "palm")
        banana = self.sensors.get(phys.sensordata, "obj_pos")
        quat = self.sensors.get(phys.sensordata, "obj_quat")
        return palm, banana, quat, jnp.broadcast_to(self.mug_pos, palm.shape)

    def observe(self, phys: PhysicsState, info: dict) -> jax.Array:
        palm, banana, quat, mug = self._points(phys)
        return jnp.concatenate([phys.qpos[..., :30], palm - banana, palm - mug, banana - mug, quat],
                               -1)

    def inside_score(self, banana_pos: jax.Array, banana_quat: jax.Array) -> jax.Array:
        """``[...]`` fraction of the banana's volume inside the mug's inner cylinder.

        Args:
          banana_pos: ``[..., 3]`` banana body position; banana_quat: ``[..., 4]`` (wxyz).
        """
        world = banana_pos[..., None, :] + rotations.quat_rotate(banana_quat[..., None, :],
                                                                 self.score_points)
        rel = world - self.mug_pos
        radial = jnp.sum(rel[..., :2] ** 2, axis=-1) < self.inner_radius ** 2
        vertical = jnp.abs(rel[..., 2]) < self.inner_half_height
        return jnp.mean((radial & vertical).astype(banana_pos.dtype), axis=-1)

    def evaluate(self, phys: PhysicsState, info: dict):
        rc = self.cfg.reward
        palm, banana, quat, mug = self._points(phys)
        dtype = phys.qpos.dtype
        contact = (self.sensors.get(phys.sensordata, "contact")[..., 0] > 0).astype(dtype)
        d_palm = jnp.linalg.norm(palm - banana, axis=-1)
        dxy = jnp.linalg.norm(banana[..., :2] - mug[..., :2], axis=-1)
        palm_xy = jnp.linalg.norm(palm[..., :2] - mug[..., :2], axis=-1)
        # Angle of the banana's y axis from the vertical: R[2, 1] = 2 (yz + wx).
        q = rotations.quat_normalize(quat)
        r21 = 2.0 * (q[..., 2] * q[..., 3] + q[..., 0] * q[..., 1])
        vertical = jnp.arccos(jnp.clip(r21, -1.0, 1.0))
        upright = jnp.pi / 2 - vertical
        lift = jnp.maximum(jnp.minimum(banana[..., 2], self.max_lift) - self.half_thickness, 0.0)
        carried = contact * (lift > self.mug_top_z)
        aligned = ((dxy < rc.center_radius)
                   & (vertical < math.radians(rc.max_vertical_deg))).astype(dtype)
        low = (lift < (self.mug_top_z + self.max_lift) / 2).astype(dtype)
        released = jnp.maximum(1.0 - contact, (lift <= self.mug_top_z).astype(dtype))
        finger_mean = jnp.mean(jnp.abs(phys.qpos[..., 6:30]), axis=-1)
        terms = {
            "reach": -rc.reach * d_palm,
            "grasp": contact * (rc.grasp + rc.grasp_lift * lift),
            "carry": carried * (rc.carry - rc.palm_mug_xy * palm_xy - rc.banana_mug_xy * dxy),
            "align": carried * (dxy < rc.align_radius) * (rc.align + rc.upright * upright),
            "center": carried * (dxy < rc.center_radius) * rc.center,
            "insert": aligned * rc.insert * (self.max_lift - lift),
            "open": aligned * low * (rc.open_bonus + rc.open_hand * (jnp.pi / 2 - finger_mean)),
            "release": aligned * released * (rc.release - rc.release_xy * dxy + rc.upright * upright),
            "free": aligned * (1.0 - contact) * (rc.free + rc.free_lift * lift),
        }
        reward = sum(terms.values())
        score = self.inside_score(banana, quat)
        metrics = {f"reward/{k}": v for k, v in terms.items()}
        metrics.update(
            score=score,
            success=(score >= self.cfg.success_threshold).astype(dtype),
            lift=lift,
            banana_mug_xy=dxy,
            vertical_angle=vertical,
            contact=contact,
        )
        return reward, metrics


def _validate(cfg: PlaceConfig) -> None:
    if cfg.score_points < 1:
        raise ValueError(f"score_points must be >= 1, got {cfg.score_points}")
    if cfg.mug_scale <= 0 or cfg.object_scale <= 0:
        raise ValueError(f"mug_scale and object_scale must be positive, got {cfg.mug_scale} "
                         f"and {cfg.object_scale}")
    if cfg.mug_bottom not in ("boxes", "cylinder"):
        raise ValueError(f"mug_bottom must be 'boxes' or 'cylinder', got {cfg.mug_bottom!r}")
    if cfg.mug_bottom == "cylinder" and cfg.physics.backend == "mjx":
        raise ValueError("mug_bottom='cylinder' needs the native backend (MJX has no "
                         "cylinder-box collision); use mug_bottom='boxes'")
    if min(cfg.hand_margin, cfg.hand_gap, cfg.mug_margin, cfg.mug_gap) < 0:
        raise ValueError("hand/mug margin and gap must be >= 0")
    if any(lo > hi for lo, hi in zip(cfg.offset_low, cfg.offset_high)):
        raise ValueError(f"offset_low {cfg.offset_low} must not exceed offset_high {cfg.offset_high}")
    if not 0.0 <= cfg.success_threshold <= 1.0:
        raise ValueError(f"success_threshold is a volume fraction in [0, 1], got {cfg.success_threshold}")
    if cfg.horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {cfg.horizon}")
