"""What every Adroit task shares: model, backend, action mapping, step loop, reset_to, render.

A task subclasses :class:`AdroitTask` and provides the scene (``build_spec``), the initial
state distribution (``sample_init``), and ``observe``/``evaluate`` (obs, reward terms,
success): pure JAX functions of the physics state, identical for both backends.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs import physics as physics_lib
from envs import scene
from envs.base import State


class AdroitTask:
    """Base class of the Adroit tasks (static data + pure ``reset``/``step``).

    Subclasses set ``self.sensors`` while building the spec and implement
    ``build_spec() -> MjSpec``, ``sample_init(key) -> (qpos [nq], qvel [nv], mocap_pos
    [nmocap, 3])``, ``observe(phys, info) -> obs`` and ``evaluate(phys, info) -> (reward,
    metrics)``.
    """

    cfg: Any

    def __init__(self, cfg: Any):
        self.cfg = cfg
        spec = self.build_spec()
        kwargs = {}
        if cfg.physics.backend == "mjx":
            scene.mjx_compatible(spec)
            for name in ("max_contact_points", "max_geom_pairs"):
                value = getattr(cfg.physics, f"mjx_{name}")
                if value is not None:
                    spec.add_numeric(name=name, data=[float(value)])
        model = spec.compile()
        physics_lib.apply_options(model, cfg.physics)
        if cfg.physics.backend == "mjx":
            kwargs["contact_sensors"] = scene.contact_masks(model, self.sensors)
        variants = self.variants()
        self.num_variants = max(len(variants), 1)
        if variants:
            fields = [self.variant_fields(model, v) for v in variants]
            if cfg.physics.backend == "native":
                from envs import objects

                kwargs["models"] = [objects.apply_object_fields(model, f) for f in fields]
            else:
                kwargs["variant_fields"] = {k: jnp.stack([jnp.asarray(f[k]) for f in fields])
                                            for k in fields[0] if not k.startswith("bvh_")
                                            and k != "geom_sameframe"}
        self.mj_model = model
        self.backend = physics_lib.make_backend(model, cfg.physics, **kwargs)
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        self._ctrl_mid = jnp.asarray((lo + hi) / 2, physics_lib.float_dtype())
        self._ctrl_half = jnp.asarray((hi - lo) / 2, physics_lib.float_dtype())
        self._init = physics_lib.initial_state(model)
        self.palm_site = model.site(scene.PALM_SITE).id
        obs = jax.eval_shape(lambda: self.observe(self._init, self._empty_info()))
        self._observation_size = int(obs.shape[-1])

    def mjx_compatible_model(self) -> mujoco.MjModel:
        """A copy of the model that ``mjx.put_model`` accepts (inverse dynamics, gradients).

        Same bodies, joints, actuators and geoms; contact sensors become placeholders and the
        cone is pyramidal when this env runs natively with elliptic cones.
        """
        if self.cfg.physics.backend == "mjx":
            return self.mj_model
        if getattr(self, "_mjx_model_copy", None) is None:
            spec = self.build_spec()
            scene.mjx_compatible(spec)
            model = spec.compile()
            physics_lib.apply_options(
                model, dataclasses.replace(self.cfg.physics, backend="mjx", solver="newton",
                                           noslip_iterations=0))
            self._mjx_model_copy = model
        return self._mjx_model_copy

    def variants(self) -> list:
        """Per-episode model variants (e.g. object scale x friction); [] for a single model."""
        return []

    def variant_fields(self, model: mujoco.MjModel, variant) -> dict:
        """The MjModel fields of one variant (see ``envs.objects.object_param_fields``)."""
        raise NotImplementedError

    # ----- contract --------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return self._observation_size

    @property
    def action_size(self) -> int:
        return int(self.mj_model.nu)

    @property
    def horizon(self) -> int:
        return int(self.cfg.horizon)

    @property
    def unwrapped(self):
        return self

    def action_to_ctrl(self, action: jax.Array) -> jax.Array:
        """``[.., 30]`` normalised action -> actuator ctrl (DexMV: clip, mid + a * half range)."""
        return self._ctrl_mid + jnp.clip(action, -1.0, 1.0) * self._ctrl_half

    def ctrl_to_action(self, ctrl: jax.Array) -> jax.Array:
        """Inverse of :meth:`action_to_ctrl` without clipping."""
        return (ctrl - self._ctrl_mid) / self._ctrl_half

    def _empty_info(self) -> dict:
        return {"steps": jnp.zeros((), jnp.int32), "truncation": jnp.zeros(())}

    def _start(self, phys: physics_lib.PhysicsState, info: dict) -> State:
        phys = self.backend.forward(phys)
        obs = self.observe(phys, info)
        _, metrics = self.evaluate(phys, info)
        return State(physics=phys, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                     metrics=jax.tree.map(jnp.zeros_like, metrics), info=info)

    def reset(self, key: jax.Array) -> State:
        """Samples an initial state (DexMV's reset distribution by default)."""
        qpos, qvel, mocap_pos = self.sample_init(key)
        variant = None
        if self.num_variants > 1:  # each episode draws its model variant
            variant = jax.random.randint(jax.random.fold_in(key, 1), (), 0, self.num_variants)
        return self.reset_to(key, qpos, qvel, mocap_pos, variant=variant)

    def reset_to(self, key: jax.Array, qpos: jax.Array, qvel: jax.Array | None = None,
                 mocap_pos: jax.Array | None = None, variant: jax.Array | int | None = None) -> State:
        """Starts an episode from a given simulator state (demo replay, recorded evaluation).

        Args:
          key: unused by the built-in tasks; kept so resets share one signature.
          qpos: ``[nq]``; qvel: ``[nv]`` (zeros if None).
          mocap_pos: ``[nmocap, 3]`` task markers (relocate: the target), model default if None.
          variant: model variant index (per-episode scale/friction), 0 if None.
        """
        del key
        m = self.mj_model
        qpos = jnp.asarray(qpos, physics_lib.float_dtype())
        if qpos.shape[-1] != m.nq:
            raise ValueError(f"qpos has {qpos.shape[-1]} entries, the model has nq={m.nq}")
        qvel = jnp.zeros(qpos.shape[:-1] + (m.nv,)) if qvel is None else jnp.asarray(qvel, physics_lib.float_dtype())
        if qvel.shape[-1] != m.nv:
            raise ValueError(f"qvel has {qvel.shape[-1]} entries, the model has nv={m.nv}")
        if mocap_pos is None:
            mocap_pos = self._init.mocap_pos
        mocap_pos = jnp.asarray(mocap_pos, physics_lib.float_dtype()).reshape(qpos.shape[:-1] + (m.nmocap, 3))
        variant = jnp.zeros(qpos.shape[:-1], jnp.int32) if variant is None else (
            jnp.asarray(variant, jnp.int32) * jnp.ones(qpos.shape[:-1], jnp.int32))
        phys = self._init.replace(qpos=qpos, qvel=qvel, mocap_pos=mocap_pos, variant=variant)
        return self._start(phys, self._empty_info())

    def step(self, state: State, action: jax.Array) -> State:
        """One control step: ``substeps`` physics steps with the same ctrl (100 Hz)."""
        phys = self.backend.step(state.physics, self.action_to_ctrl(action))
        steps = state.info["steps"] + 1
        truncation = (steps >= self.horizon).astype(physics_lib.float_dtype())
        info = dict(state.info, steps=steps, truncation=truncation)
        obs = self.observe(phys, info)
        reward, metrics = self.evaluate(phys, info)
        return state.replace(physics=phys, obs=obs, reward=reward, done=truncation,
                             metrics=metrics, info=info)

    # ----- rendering -------------------------------------------------------------------
    def render(self, physics: physics_lib.PhysicsState, *, width: int = 320, height: int = 240,
               camera: str | int | None = None) -> np.ndarray:
        """RGB frames ``[T, H, W, 3]`` (uint8) of physics states with a leading time axis.

        Headless: set ``MUJOCO_GL=egl`` (GPU) or ``osmesa`` (CPU) before importing mujoco.
        """
        from envs import render as render_lib

        return render_lib.render_states(self.mj_model, physics, width=width, height=height,
                                        camera=camera)


