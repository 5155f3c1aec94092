"""Relocate: pick up a YCB object and bring it to a random goal (DexMV's ``YCBRelocate``).

Defaults follow DexMV's training setup (reference section 1.5): object scale 0.8, horizon
400, 39-d observation ``[qpos[:30], palm-obj, palm-target, obj-target]``, the deterministic
object x (``0.15*rs - 0.1``), y ~ U(-0.15, 0.15)*rs with rs 0.25 (0.1 for the mustard bottle),
and the target drawn from x ~ U(-0.3, 0.1), y ~ U(-0.15, 0.15), z ~ U(0.15, 0.25).
Success (the paper's definition) is |object - target| < 0.1 at the end of the episode; the
env reports it every step in ``metrics["success"]`` and trainers read the last step.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs import objects, scene
from envs.adroit import AdroitTask
from envs.physics import PhysicsConfig, PhysicsState


@dataclasses.dataclass(frozen=True)
class RelocateReward:
    """DexMV's relocate reward coefficients (reference section 1.5)."""

    reach: float = 0.1  # -reach * |palm - obj|
    contact: float = 0.1  # bonus while the hand touches the object
    lift: float = 50.0  # * lift height, while in contact
    lift_threshold: float = 0.015  # lift above which the carry terms switch on
    carry: float = 2.0
    palm_target: float = 0.5
    obj_target: float = 1.5
    goal_radius: float = 0.1  # the 1/(d + eps) bonus switches on inside it
    goal_eps: float = 0.01


@dataclasses.dataclass(frozen=True)
class RelocateConfig:
    """Relocate task configuration (all DexMV values by default)."""

    obj: str = "mug"
    object_scale: float = 0.8
    friction: tuple[float, float, float] = (1.0, 0.5, 0.01)
    collision: str = "primitives"  # "primitives" | "hull": the object's collision geometry
    object_margin: float = 0.0  # contact margin of the object geoms (DexMV's default 0.003)
    object_solref: tuple[float, float] = (-6000.0, -300.0)  # DexMV: direct stiffness/damping
    object_condim: int = 4
    horizon: int = 400
    randomness_scale: float | None = None  # None: 0.25, or 0.1 for the mustard bottle (DexMV)
    target_low: tuple[float, float, float] = (-0.30, -0.15, 0.15)
    target_high: tuple[float, float, float] = (0.10, 0.15, 0.25)
    success_threshold: float = 0.1
    # Per-episode variation inside one batch (each episode draws one combination): object
    # scales (collision geometry and dynamics; the visual mesh keeps object_scale) and
    # multipliers of the sliding friction. Empty = fixed object_scale / friction.
    scale_choices: tuple[float, ...] = ()
    friction_choices: tuple[float, ...] = ()
    reward: RelocateReward = RelocateReward()
    physics: PhysicsConfig = PhysicsConfig()


def default_config(obj: str = "mug") -> RelocateConfig:
    return RelocateConfig(obj=obj)


class Relocate(AdroitTask):
    """The relocate task for one YCB object (see module docstring)."""

    def __init__(self, cfg: RelocateConfig):
        self.info = objects.object_info(cfg.obj)  # raises on unknown names, listing valid ones
        if cfg.obj not in objects.RELOCATE_OBJECTS:
            raise ValueError(
                f"{cfg.obj!r} is not a relocate object; valid: {list(objects.RELOCATE_OBJECTS)}"
            )
        super().__init__(cfg)
        m = self.mj_model
        self.object_body = m.body("object").id
        self.object_qpos = m.jnt_qposadr[m.joint("object_joint").id]
        self.half_height = 0.5 * self.info.size[2]  # unscaled, as DexMV's reward uses it

    @property
    def randomness_scale(self) -> float:
        if self.cfg.randomness_scale is not None:
            return self.cfg.randomness_scale
        return 0.1 if self.cfg.obj == "mustard_bottle" else 0.25

    def build_spec(self) -> mujoco.MjSpec:
        cfg = self.cfg
        spec = scene.load_adroit_spec()
        scene.apply_dexmv_hand_edits(spec, variant="relocate")
        info = objects.object_info(cfg.obj)
        # DexMV places the object at the unscaled half height: scaled objects drop a few mm.
        self.object_geoms = objects.add_object(spec, cfg.obj, scale=cfg.object_scale, friction=cfg.friction,
                           collision=cfg.collision, body_name="object",
                           margin=cfg.object_margin, solref=cfg.object_solref, condim=cfg.object_condim,
                           pos=(0.0, 0.0, info.size[2] / 2))
        objects.add_target_marker(spec, cfg.obj, scale=cfg.object_scale, body_name="target")
        self.sensors = scene.add_sensors(spec, [
            ("palm", "site_pos", scene.PALM_SITE),
            ("obj_pos", "body_pos", "object"),
            ("obj_quat", "body_quat", "object"),
            ("contact", "contact", (scene.HAND_ROOT_BODY, "object")),
        ])
        return spec

    def variants(self) -> list:
        if not (self.cfg.scale_choices or self.cfg.friction_choices):
            return []
        if self.cfg.collision != "primitives" and self.cfg.scale_choices:
            raise ValueError("scale_choices needs collision='primitives' (hull geometry cannot rescale)")
        scales = self.cfg.scale_choices or (self.cfg.object_scale,)
        frictions = self.cfg.friction_choices or (1.0,)
        return [(float(s), float(f)) for s in scales for f in frictions]

    def variant_fields(self, model: mujoco.MjModel, variant) -> dict:
        scale, friction = variant
        f = np.asarray(self.cfg.friction, np.float64) * np.array([friction, 1.0, 1.0])
        return objects.object_param_fields(model, self.object_geoms, scale, f)

    def sample_init(self, key: jax.Array):
        m = self.mj_model
        k_obj, k_target = jax.random.split(key)
        rs = self.randomness_scale
        qpos = self._init.qpos
        # DexMV draws x from U(0.15, 0.15): a deterministic 0.15*rs - 0.1.
        x = 0.15 * rs - 0.1
        y = jax.random.uniform(k_obj, (), minval=-0.15, maxval=0.15) * rs
        qpos = qpos.at[self.object_qpos].set(x).at[self.object_qpos + 1].set(y)
        target = jax.random.uniform(k_target, (3,), minval=jnp.asarray(self.cfg.target_low),
                                    maxval=jnp.asarray(self.cfg.target_high))
        mocap_pos = self._init.mocap_pos.at[0].set(target)
        return qpos, jnp.zeros(m.nv), mocap_pos

    # ----- task logic (pure JAX, both backends) ------------------------------------------
    def _points(self, phys: PhysicsState):
        palm = self.sensors.get(phys.sensordata, "palm")
        obj = self.sensors.get(phys.sensordata, "obj_pos")
        target = phys.mocap_pos[..., 0, :]
        return palm, obj, target

    def observe(self, phys: PhysicsState, info: dict) -> jax.Array:
        palm, obj, target = self._points(phys)
        return jnp.concatenate([phys.qpos[..., :30], palm - obj, palm - target, obj - target], -1)

    def evaluate(self, phys: PhysicsState, info: dict):
        rc = self.cfg.reward
        palm, obj, target = self._points(phys)
        contact = (self.sensors.get(phys.sensordata, "contact")[..., 0] > 0).astype(phys.qpos.dtype)
        d_palm_obj = jnp.linalg.norm(palm - obj, axis=-1)
        d_palm_target = jnp.linalg.norm(palm - target, axis=-1)
        d_obj_target = jnp.linalg.norm(obj - target, axis=-1)
        lift = jnp.maximum(jnp.minimum(obj[..., 2], target[..., 2]) - self.half_height, 0.0)
        lifted = contact * (lift > rc.lift_threshold)
        near = lifted * (d_obj_target < rc.goal_radius)
        terms = {
            "reach": -rc.reach * d_palm_obj,
            "contact": rc.contact * contact,
            "lift": rc.lift * lift * contact,
            "carry": lifted * (rc.carry - rc.palm_target * d_palm_target - rc.obj_target * d_obj_target),
            "goal": near / (d_obj_target + rc.goal_eps),
        }
        reward = sum(terms.values())
        metrics = {f"reward/{k}": v for k, v in terms.items()}
        if self.num_variants > 1:
            table = jnp.asarray(self.variants(), jnp.float32)
            metrics.update(object_scale=table[phys.variant, 0], friction_scale=table[phys.variant, 1])
        metrics.update(
            success=(d_obj_target < self.cfg.success_threshold).astype(phys.qpos.dtype),
            obj_target_dist=d_obj_target,
            lift=lift,
            contact=contact,
        )
        return reward, metrics
