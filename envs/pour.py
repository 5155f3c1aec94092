"""Pour: lift a mug of water particles and pour them into a tank (DexMV's ``WaterPouringEnv``).

Defaults follow DexMV's training setup (reference section 1.6):

- The mug is YCB 025_mug at scale 1.0 with DexMV's mass for its pour mug (1.007 kg), MuJoCo's
  default friction (1, 0.005, 0.0001), condim 4 and contact margin 0.003. It starts at
  ``tank + (0.22, 0)`` on the table in DexMV's rest orientation (handle along +y).
- Water: ``num_particles`` (12) spheres of radius 0.01 m (density 1000) filling a 2 x 2
  column bottom-up with spacing 0.012, centred 0.06 m above the mug (DexMV's 2 x 2 x 3
  ``composite type="particle"``). MuJoCo >= 3 has no particle composite, so each particle is
  a body with three slide joints (damping 0.01) along the world axes, as MuJoCo 2.0 built it.
- The tank: 0.15 x 0.15 x 0.12 m (DexMV's training size) at (-0.08, -0.1, 0): a bottom and four
  walls of DexMV's ``create_water_tank``. Its collision boxes are 4x thicker than the visual
  ones (half thickness 0.012 vs 0.003, wall thickness 0.006), so the inner walls sit 15 mm
  inside the footprint, and span z in [0, tank_z]. The site ``pouring_site`` is at
  ``(tank_x + 0.05, tank_y, tank_z + 0.12)``.
- Reset: the mug (and every particle with it) moves by ``(U(-0.06, 0.04), U(0, 0.1)) * rs``
  with rs = 1. Horizon 200.
- Observation, 43-d: ``[qpos[:30], palm - mug, palm - site, mug - site, mug quat (wxyz)]``.
- Hand: DexMV's ``adroit_pour.xml`` variant: the second palm box, a forearm capsule of
  (0.08, 0.053) and a wrist capsule of (0.025, 0.02); and, as in all of DexMV's hand models,
  no little-finger metacarpal box and WRJ0 damping 0.05 / armature 0.001
  (:func:`dexmv_hand_fixes`).

``metrics["score"]`` is the fraction of particles in the tank: strictly inside its footprint
and at 0 < z < tank_z / 2 (DexMV's ``check_success_particles``, its
``get_current_water_percentage``); ``success`` is ``score >= success_threshold``. The paper
reports the mean score at the end of the episode ("% particles in container").

Fidelity (``python -m benchmarks.fidelity_pour_place``): DexMV's released pour policy reaches
a mean final score of 0.52 +- 0.02 over 100 episodes here (native backend), against 0.47 in a
port of DexMV's original env to MuJoCo 4.0.1 (30 episodes).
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

MUJOCO_DEFAULT_FRICTION = (1.0, 0.005, 0.0001)  # DexMV passes none for the mug, tank, water

# DexMV's adroit_pour.xml hand collision geometry beyond the common DexMV edits: (radius, half length).
POUR_FOREARM_CAPSULE = (0.08, 0.053)
POUR_WRIST_CAPSULE = (0.025, 0.02)
WATER_RGBA = (0.3216, 0.3569, 0.9804, 0.6)
TANK_RGBA = (0.9, 0.9, 0.3, 1.0)


@dataclasses.dataclass(frozen=True)
class PourReward:
    """DexMV's pour reward coefficients (reference section 1.6)."""

    reach: float = 0.1  # -reach * |palm - mug|
    contact: float = 0.1  # bonus while the hand touches the mug
    lift: float = 50.0  # * lift height, while in contact
    lift_threshold: float = 0.06  # lift above which the carry terms switch on
    carry: float = 2.0
    palm_site: float = 0.5
    mug_site: float = 1.5
    pour_radius: float = 0.05  # mug-site distance inside which pouring is rewarded
    pour_eps: float = 0.03  # 1 / max(d, pour_eps)
    tilt: float = 100.0  # * tilt angle of the mug's z axis (rad)
    in_tank: float = 100.0  # * fraction of particles in the tank
    drop: float = 0.1  # -drop * fraction of particles neither in the mug nor above the tank
    above_margin: float = 0.01  # "above the tank": footprint grown by this, z > 0
    mug_top_allowance: float = 0.05  # "in the mug": its box, plus this much above the rim


@dataclasses.dataclass(frozen=True)
class PourConfig:
    """Pour task configuration (all DexMV values by default)."""

    object_scale: float = 1.0
    # kg at object_scale 1.0 (DexMV's pour mug, collision v2), scaled by scale**3 like DexMV's
    # density-based masses; None: the relocate mug's mass rule (0.81 kg at scale 1.0)
    object_mass: float | None = 1.007
    friction: tuple[float, float, float] = MUJOCO_DEFAULT_FRICTION
    collision: str = "primitives"  # the mug's collision geometry: the hull has no cavity
    object_margin: float = 0.003  # DexMV's default for its YCB objects
    object_solref: tuple[float, float] = (0.02, 1.0)  # MuJoCo's default (DexMV passes none)
    object_condim: int = 4
    num_particles: int = 12
    particle_radius: float = 0.01
    particle_spacing: float = 0.012
    particle_damping: float = 0.01
    water_center: tuple[float, float, float] = (0.0, 0.0, 0.06)  # above the mug's body origin
    tank_size: tuple[float, float, float] = (0.15, 0.15, 0.12)
    tank_pos: tuple[float, float] = (-0.08, -0.1)
    tank_thickness: float = 0.006
    mug_init_offset: tuple[float, float] = (0.22, 0.0)  # mug start relative to the tank
    offset_low: tuple[float, float] = (-0.06, 0.0)
    offset_high: tuple[float, float] = (0.04, 0.1)
    randomness_scale: float = 1.0
    horizon: int = 200
    success_threshold: float = 0.5
    reward: PourReward = PourReward()
    physics: PhysicsConfig = PhysicsConfig()


def default_config() -> PourConfig:
    return PourConfig()


def particle_offsets(n: int, spacing: float) -> np.ndarray:
    """``[n, 3]`` particle positions relative to the water centre.

    Layers of 2 x 2 particles stacked bottom-up (the last layer may be partial), centred on
    the full layers' grid: n = 12 gives DexMV's 2 x 2 x 3 grid at +-spacing/2, 0, +-spacing.
    """
    if n < 1:
        raise ValueError(f"num_particles must be >= 1, got {n}")
    layers = math.ceil(n / 4)
    cells = [(ix, iy, iz) for iz in range(layers) for ix in range(2) for iy in range(2)][:n]
    return spacing * (np.asarray(cells, float) - np.array([0.5, 0.5, (layers - 1) / 2]))


def tank_boxes(size, thickness: float):
    """DexMV's tank in the tank frame: ``[(pos, collision half size, visual half size)] * 5``.

    Bottom first, then the +x, +y, -x, -y walls. The collision boxes are 4x thicker than the
    visual ones around the same centres (as DexMV's ``create_water_tank``).
    """
    x, y, z = (float(s) / 2 for s in size)
    t = thickness / 2
    pos = [(0, 0, t), (x - t, 0, z), (0, y - t, z), (-x + t, 0, z), (0, -y + t, z)]
    c = 4 * t
    collision = [(x, y, c), (c, y, z), (x, c, z), (c, y, z), (x, c, z)]
    visual = [(x - 2 * t, y - 2 * t, t), (t, y, z), (x - 2 * t, t, z), (t, y, z), (x - 2 * t, t, z)]
    return [tuple(np.asarray(v, float) for v in b) for b in zip(pos, collision, visual)]


def add_tank(spec: mujoco.MjSpec, *, name: str, pos, size, thickness: float,
             rgba=TANK_RGBA) -> tuple[str, ...]:
    """Adds DexMV's open water tank (5 boxes) as a static body; returns the collision geom names."""
    if len(size) != 3 or min(size) <= 0:
        raise ValueError(f"tank size must be 3 positive numbers, got {size!r}")
    if not 0 < thickness < min(size[:2]) / 2:
        raise ValueError(f"tank thickness must be in (0, {min(size[:2]) / 2}), got {thickness!r}")
    body = spec.worldbody.add_body()
    body.name = name
    body.pos = np.asarray(pos, float)
    names = []
    for i, (p, half, vis) in enumerate(tank_boxes(size, thickness)):
        g = body.add_geom()
        g.name = f"{name}_{i}"
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.pos, g.size = p, half
        # The Adroit defaults would give friction (1, 0.5, 0.01) and margin 0.0005: DexMV's
        # tank has MuJoCo's defaults.
        g.friction = np.asarray(MUJOCO_DEFAULT_FRICTION)
        g.margin, g.gap = 0.0, 0.0
        g.condim = 3
        g.group = 2
        g.rgba = np.array([0.5, 0.5, 0.5, 0.3])
        names.append(g.name)
        v = body.add_geom()
        v.type = mujoco.mjtGeom.mjGEOM_BOX
        v.pos, v.size = p, vis
        v.contype = v.conaffinity = 0
        v.group = 1
        v.density = 0.0
        v.rgba = np.asarray(rgba, float)
    return tuple(names)


def add_particles(spec: mujoco.MjSpec, centers: np.ndarray, *, radius: float, damping: float,
                  prefix: str = "water", rgba=WATER_RGBA) -> tuple[str, ...]:
    """One body per particle with x, y, z slide joints (MuJoCo 2.0's particle composite).

    Args:
      centers: ``[n, 3]`` initial world positions (the bodies' positions; joint qpos 0).

    Returns:
      The body names, in qpos order (3 slide coordinates each, x, y, z).
    """
    names = []
    for i, c in enumerate(np.asarray(centers, float)):
        body = spec.worldbody.add_body()
        body.name = f"{prefix}_{i}"
        body.pos = c
        for axis, label in zip(np.eye(3), "xyz"):
            j = body.add_joint()
            j.name = f"{prefix}_{i}_{label}"
            j.type = mujoco.mjtJoint.mjJNT_SLIDE
            j.axis = axis
            j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
            # the Adroit defaults add armature and friction loss, DexMV's composite has neither
            j.damping = np.array([damping, 0.0, 0.0])
            j.armature = 0.0
            j.frictionloss = 0.0
        g = body.add_geom()
        g.name = f"{prefix}_{i}_geom"
        g.type = mujoco.mjtGeom.mjGEOM_SPHERE
        g.size = np.array([radius, 0.0, 0.0])
        g.density = 1000.0
        g.friction = np.asarray(MUJOCO_DEFAULT_FRICTION)
        g.margin, g.gap = 0.0, 0.0
        g.condim = 3
        g.rgba = np.asarray(rgba, float)
        names.append(body.name)
    return tuple(names)


def dexmv_hand_fixes(spec: mujoco.MjSpec) -> None:
    """Where the gymnasium hand differs from all three of DexMV's hand models (in place).

    - WRJ0 (wrist pitch): damping 0.05 and armature 0.001 in DexMV; the gymnasium model has
      WRJ1's 0.5 and 0.005. With the gymnasium values DexMV's released policies fail more
      often (100 episodes): pour loses the mug while turning it (score 0.25 against 0.52),
      place inside drops to 0.09 from 0.22.
    - DexMV comments the little-finger metacarpal box ``C_lfmetacarpal`` out.
    """
    wrist = spec.joint("WRJ0")
    wrist.damping = np.array([0.05, 0.0, 0.0])  # MuJoCo 4: (linear, two nonlinear terms)
    wrist.armature = 0.001
    box = spec.geom("C_lfmetacarpal")
    if box is not None:
        spec.delete(box)


def _pour_hand_geoms(spec: mujoco.MjSpec) -> None:
    """DexMV's adroit_pour.xml hand (on top of ``scene.apply_dexmv_hand_edits``)."""
    dexmv_hand_fixes(spec)
    spec.geom("C_forearm1").size = np.array([*POUR_FOREARM_CAPSULE, 0.0])
    spec.geom("C_wrist").size = np.array([*POUR_WRIST_CAPSULE, 0.0])


class Pour(AdroitTask):
    """The pour task (see module docstring)."""

    def __init__(self, cfg: PourConfig):
        _validate(cfg)
        self.cfg = cfg
        self.info_mug = objects.object_info("mug")
        dtype = physics_lib.float_dtype()
        self.tank_xy = jnp.asarray(cfg.tank_pos, dtype)
        self.half_height = 0.5 * self.info_mug.size[2]  # unscaled, as DexMV's reward uses it
        super().__init__(cfg)
        m = self.mj_model
        self.mug_body = m.body("mug").id
        self.mug_qpos = int(m.jnt_qposadr[m.joint("mug_joint").id])
        first = m.joint("water_0_x").id
        self.particle_qpos = int(m.jnt_qposadr[first])
        n = cfg.num_particles
        adr = m.jnt_qposadr[[m.joint(f"water_{i}_{a}").id for i in range(n) for a in "xyz"]]
        if not np.array_equal(adr, np.arange(self.particle_qpos, self.particle_qpos + 3 * n)):
            raise AssertionError("particle slide joints are not contiguous in qpos")
        self.particle_pos0 = jnp.asarray(m.body_pos[[m.body(f"water_{i}").id for i in range(n)]],
                                         self._init.qpos.dtype)

    @property
    def num_particles(self) -> int:
        return int(self.cfg.num_particles)

    def _mug_pos0(self) -> np.ndarray:
        cfg = self.cfg
        return np.array([cfg.tank_pos[0] + cfg.mug_init_offset[0],
                         cfg.tank_pos[1] + cfg.mug_init_offset[1], self.info_mug.size[2] / 2])

    def _site_pos(self) -> np.ndarray:
        cfg = self.cfg
        return np.array([cfg.tank_pos[0] + 0.05, cfg.tank_pos[1], cfg.tank_size[2] + 0.12])

    def build_spec(self) -> mujoco.MjSpec:
        cfg = self.cfg
        spec = scene.load_adroit_spec()
        scene.apply_dexmv_hand_edits(spec, variant="pour")
        _pour_hand_geoms(spec)
        mug0 = self._mug_pos0()
        mass_at_08 = (None if cfg.object_mass is None
                      else cfg.object_mass * objects.REFERENCE_SCALE**3)
        self.mug_geoms = objects.add_object(
            spec, "mug", scale=cfg.object_scale, friction=cfg.friction, collision=cfg.collision,
            body_name="mug", pos=mug0, solref=cfg.object_solref, condim=cfg.object_condim,
            margin=cfg.object_margin, mass_at_08=mass_at_08)
        # The pouring site rides on a mocap body: its position is simulator state, like
        # relocate's target (and the native backend needs at least one mocap body).
        marker = spec.worldbody.add_body()
        marker.name = "pouring_target"
        marker.mocap = True
        marker.pos = self._site_pos()
        site = marker.add_site()
        site.name = "pouring_site"
        site.size = np.array([0.01, 0.0, 0.0])
        site.group = 1
        site.rgba = np.array([0.0, 1.0, 0.0, 0.0])
        add_tank(spec, name="water_tank", pos=(cfg.tank_pos[0], cfg.tank_pos[1], 0.0),
                 size=cfg.tank_size, thickness=cfg.tank_thickness)
        centers = mug0 + np.asarray(cfg.water_center) + particle_offsets(cfg.num_particles,
                                                                         cfg.particle_spacing)
        add_particles(spec, centers, radius=cfg.particle_radius, damping=cfg.particle_damping)
        self.sensors = scene.add_sensors(spec, [
            ("palm", "site_pos", scene.PALM_SITE),
            ("obj_pos", "body_pos", "mug"),
            ("obj_quat", "body_quat", "mug"),
            ("contact", "contact", (scene.HAND_ROOT_BODY, "mug")),
        ])
        return spec

    def sample_init(self, key: jax.Array):
        cfg = self.cfg
        low = jnp.asarray(cfg.offset_low)
        high = jnp.asarray(cfg.offset_high)
        offset = jax.random.uniform(key, (2,), minval=low, maxval=high) * cfg.randomness_scale
        qpos = self._init.qpos
        qpos = qpos.at[self.mug_qpos:self.mug_qpos + 2].add(offset.astype(qpos.dtype))
        # Every particle moves with the mug (its slide coordinates start at the offset).
        shift = jnp.tile(jnp.concatenate([offset, jnp.zeros(1)]), self.num_particles)
        start = self.particle_qpos
        qpos = qpos.at[start:start + 3 * self.num_particles].set(shift.astype(qpos.dtype))
        return qpos, jnp.zeros(self.mj_model.nv), self._init.mocap_pos

    # ----- task logic (pure JAX, both backends) ------------------------------------------
    def particle_positions(self, phys: PhysicsState) -> jax.Array:
        """``[..., n, 3]`` world positions of the water particles."""
        n = self.num_particles
        q = phys.qpos[..., self.particle_qpos:self.particle_qpos + 3 * n]
        return self.particle_pos0 + q.reshape(q.shape[:-1] + (n, 3))

    def _points(self, phys: PhysicsState):
        palm = self.sensors.get(phys.sensordata, "palm")
        mug = self.sensors.get(phys.sensordata, "obj_pos")
        quat = self.sensors.get(phys.sensordata, "obj_quat")
        return palm, mug, quat, phys.mocap_pos[..., 0, :]

    def observe(self, phys: PhysicsState, info: dict) -> jax.Array:
        palm, mug, quat, site = self._points(phys)
        return jnp.concatenate([phys.qpos[..., :30], palm - mug, palm - site, mug - site, quat], -1)

    def in_tank(self, particles: jax.Array) -> jax.Array:
        """``[..., n]`` 1.0 where a particle is inside the tank (DexMV's ``check_success_particles``)."""
        half = jnp.asarray(self.cfg.tank_size[:2]) / 2
        rel = particles[..., :2] - self.tank_xy
        inside_xy = jnp.all(jnp.abs(rel) < half, axis=-1)
        z = particles[..., 2]
        inside = inside_xy & (z > 0) & (z < self.cfg.tank_size[2] / 2)
        return inside.astype(particles.dtype)

    def _above_tank(self, particles: jax.Array) -> jax.Array:
        half = jnp.asarray(self.cfg.tank_size[:2]) / 2 + self.cfg.reward.above_margin
        rel = particles[..., :2] - self.tank_xy
        return jnp.all(jnp.abs(rel) < half, axis=-1) & (particles[..., 2] > 0)

    def _in_mug(self, particles: jax.Array, mug: jax.Array, quat: jax.Array) -> jax.Array:
        # DexMV's box test in the mug frame, with extra room above the rim.
        local = rotations.quat_rotate(rotations.quat_conj(quat)[..., None, :],
                                      particles - mug[..., None, :])
        half = jnp.asarray(self.info_mug.size) / 2
        top = half[2] + self.cfg.reward.mug_top_allowance
        return (jnp.all(jnp.abs(local[..., :2]) < half[:2], axis=-1)
                & (local[..., 2] > -half[2]) & (local[..., 2] < top))

    def evaluate(self, phys: PhysicsState, info: dict):
        rc = self.cfg.reward
        palm, mug, quat, site = self._points(phys)
        dtype = phys.qpos.dtype
        contact = (self.sensors.get(phys.sensordata, "contact")[..., 0] > 0).astype(dtype)
        particles = self.particle_positions(phys)
        tank = self.in_tank(particles)
        score = jnp.mean(tank, axis=-1)
        dropped = ~self._in_mug(particles, mug, quat) & ~self._above_tank(particles)
        drop_ratio = jnp.mean(dropped.astype(dtype), axis=-1)
        d_palm_mug = jnp.linalg.norm(palm - mug, axis=-1)
        d_palm_site = jnp.linalg.norm(palm - site, axis=-1)
        d_mug_site = jnp.linalg.norm(mug - site, axis=-1)
        lift = jnp.maximum(jnp.minimum(mug[..., 2], site[..., 2]) - self.half_height, 0.0)
        lifted = contact * (lift > rc.lift_threshold)
        near = lifted * (d_mug_site < rc.pour_radius)
        # The mug's z axis in the world: its z component is cos(tilt).
        x, y = quat[..., 1], quat[..., 2]
        qn = jnp.sum(quat * quat, axis=-1)
        cos_tilt = jnp.clip(1.0 - 2.0 * (x * x + y * y) / qn, -1.0, 1.0)
        tilt = jnp.arccos(cos_tilt)
        terms = {
            "reach": -rc.reach * d_palm_mug,
            "contact": rc.contact * contact,
            "lift": rc.lift * lift * contact,
            "carry": lifted * (rc.carry - rc.palm_site * d_palm_site - rc.mug_site * d_mug_site),
            "goal": near / jnp.maximum(d_mug_site, rc.pour_eps),
            "tilt": near * rc.tilt * tilt,
            "pour": near * rc.in_tank * score,
            "drop": -rc.drop * drop_ratio,
        }
        reward = sum(terms.values())
        metrics = {f"reward/{k}": v for k, v in terms.items()}
        metrics.update(
            score=score,
            success=(score >= self.cfg.success_threshold).astype(dtype),
            drop_ratio=drop_ratio,
            lift=lift,
            tilt=tilt,
            contact=contact,
        )
        return reward, metrics


def _validate(cfg: PourConfig) -> None:
    if cfg.collision != "primitives":
        raise ValueError(f"pour needs collision='primitives', got {cfg.collision!r}: the "
                         "'hull' mug is convex and has no cavity to hold the water")
    if cfg.num_particles < 1:
        raise ValueError(f"num_particles must be >= 1, got {cfg.num_particles}")
    if cfg.particle_radius <= 0 or cfg.particle_spacing <= 0:
        raise ValueError("particle_radius and particle_spacing must be positive, got "
                         f"{cfg.particle_radius} and {cfg.particle_spacing}")
    if len(cfg.tank_size) != 3 or min(cfg.tank_size) <= 0:
        raise ValueError(f"tank_size must be 3 positive numbers, got {cfg.tank_size!r}")
    if any(lo > hi for lo, hi in zip(cfg.offset_low, cfg.offset_high)):
        raise ValueError(f"offset_low {cfg.offset_low} must not exceed offset_high {cfg.offset_high}")
    if not 0.0 <= cfg.success_threshold <= 1.0:
        raise ValueError(f"success_threshold is a particle fraction in [0, 1], got {cfg.success_threshold}")
    if cfg.horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {cfg.horizon}")
