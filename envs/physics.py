"""Swappable physics backends behind one functional API.

Both backends advance the same :class:`PhysicsState` and fill the same ``sensordata``
(the scene declares its sensors: palm position, object pose, hand-object contact, ...),
so task logic (obs, reward, reset, success) is written once, in JAX, on top of either.

* ``native``: MuJoCo C through ``jax.pure_callback`` inside the jitted program. Under
  ``jax.vmap`` the callback receives the whole batch at once (``vmap_method="broadcast_all"``)
  and runs it with ``mujoco.rollout`` on a thread pool. The CPU default: on 2 CPU cores it is
  30-100x faster than MJX for the Adroit scene. Not differentiable.
* ``mjx``: MuJoCo XLA (JAX implementation). For GPUs, gradients and parity checks.

Only ``qpos, qvel, mocap_pos, mocap_quat, time, qacc_warmstart`` persist between steps:
everything else MuJoCo recomputes from them, which makes the two backends interchangeable
and lets ``reset_to`` start from any recorded simulator state.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import threading
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

BACKENDS = ("native", "mjx")

_HOST_STACK_BYTES = 64 << 20
_host_executor = None
_host_executor_lock = threading.Lock()
_ROLLOUT_POOLS: dict = {}
_FORWARD_POOLS: dict = {}


def _large_stack_executor(nthread: int, prefix: str):
    """A thread pool of ``nthread`` workers, each with a ``_HOST_STACK_BYTES`` stack.

    ``threading.stack_size`` applies to threads started while it is set, so every worker is
    started (one task each, held at a barrier) before the size is restored.
    """
    import concurrent.futures

    old = threading.stack_size(_HOST_STACK_BYTES)
    try:
        pool = concurrent.futures.ThreadPoolExecutor(nthread, thread_name_prefix=prefix)
        started = threading.Barrier(nthread)
        list(pool.map(lambda _: started.wait(), range(nthread)))
    finally:
        threading.stack_size(old)
    return pool


def _forward_pool(nthread: int):
    """The thread pool of ``nthread`` workers for batched ``mj_forward`` (one per process and size).

    Its threads get the host thread's large stack (see :func:`_on_host_thread`).
    """
    pool = _FORWARD_POOLS.get(nthread)
    if pool is None:
        pool = _FORWARD_POOLS[nthread] = _large_stack_executor(nthread, "mujoco-forward")
    return pool


def _on_host_thread(fn, *args):
    """Runs ``fn`` on a dedicated thread with a large stack and waits for it.

    XLA's CPU callback threads have small stacks; MuJoCo's collision and solver code
    overflowed them (segfaults inside ``lax.scan``), so host physics runs on our own thread.
    """
    global _host_executor
    if _host_executor is None:
        with _host_executor_lock:
            if _host_executor is None:
                _host_executor = _large_stack_executor(1, "mujoco-host")
    return _host_executor.submit(fn, *args).result()


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Simulator settings shared by both backends.

    ``None`` picks the backend's default. ``iterations``/``ls_iterations``: native uses
    MuJoCo's (20 / 50); MJX uses 4 / 6, which on the Adroit scene keeps contacts stable
    while stepping ~3-10x faster than the defaults (stack_and_assets.md section 6).
    ``cone``: native uses DexMV's elliptic cones; MJX pyramidal, because MJX does not
    support the hand's condim-1 self-contact pairs with elliptic cones.
    ``noslip_iterations``: native uses DexMV's 20 (it holds grasps); MJX has no noslip.
    Set them explicitly (and ``noslip_iterations=0``) when comparing backends.
    """

    backend: str = "native"
    timestep: float = 0.002
    substeps: int = 5
    solver: str = "newton"  # MJX supports newton and cg; DexMV used PGS, which MJX rejects
    cone: str | None = None  # "elliptic" | "pyramidal"
    iterations: int | None = None
    ls_iterations: int | None = None
    noslip_iterations: int | None = None  # native: DexMV's 20; MJX has no noslip solver
    nthread: int = 0  # native: worker threads, 0 = all CPU cores
    # MJX only: caps on the contacts it allocates (MJX numerics ``max_contact_points`` and
    # ``max_geom_pairs``). The 12-box objects give the relocate scene 852 contact slots; a
    # 64/64 cap stepped ~7x faster on a 2-core CPU (batch 64). None = no cap (exact).
    mjx_max_contact_points: int | None = None
    mjx_max_geom_pairs: int | None = None


_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG,
            "pgs": mujoco.mjtSolver.mjSOL_PGS}
_CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}


def apply_options(model: mujoco.MjModel, cfg: PhysicsConfig) -> mujoco.MjModel:
    """Writes the solver options of ``cfg`` into ``model`` (in place) and returns it."""
    if cfg.backend not in BACKENDS:
        raise ValueError(f"unknown physics backend {cfg.backend!r}; valid: {list(BACKENDS)}")
    if cfg.solver not in _SOLVERS:
        raise ValueError(f"unknown solver {cfg.solver!r}; valid: {list(_SOLVERS)}")
    cone = cfg.cone or ("pyramidal" if cfg.backend == "mjx" else "elliptic")
    if cone not in _CONES:
        raise ValueError(f"unknown cone {cfg.cone!r}; valid: {list(_CONES)}")
    if cfg.backend == "mjx" and cfg.solver == "pgs":
        raise ValueError("the mjx backend supports solver 'newton' or 'cg', not 'pgs'")
    noslip = cfg.noslip_iterations if cfg.noslip_iterations is not None else (0 if cfg.backend == "mjx" else 20)
    if cfg.backend == "mjx" and noslip:
        raise ValueError("the mjx backend has no noslip solver: set noslip_iterations=0")
    mjx_defaults = cfg.backend == "mjx"
    model.opt.timestep = cfg.timestep
    model.opt.solver = _SOLVERS[cfg.solver]
    model.opt.cone = _CONES[cone]
    model.opt.iterations = cfg.iterations if cfg.iterations is not None else (4 if mjx_defaults else 20)
    model.opt.ls_iterations = (
        cfg.ls_iterations if cfg.ls_iterations is not None else (6 if mjx_defaults else 50)
    )
    model.opt.noslip_iterations = noslip
    return model


@struct.dataclass
class PhysicsState:
    """The persistent simulator state (leading batch axes when vmapped).

    Attributes:
      qpos: ``[nq]``; qvel: ``[nv]``; mocap_pos: ``[nmocap, 3]``; mocap_quat: ``[nmocap, 4]``.
      time: ``[]`` simulated seconds.
      qacc_warmstart: ``[nv]`` solver warm start (MJX only; native restarts cold each env step).
      sensordata: ``[nsensordata]`` the scene's sensors, computed at the last physics step.
      variant: ``[]`` int32 index of the model variant this element runs on (per-episode
        object scale / friction; 0 when the env has a single model).
    """

    qpos: jax.Array
    qvel: jax.Array
    mocap_pos: jax.Array
    mocap_quat: jax.Array
    time: jax.Array
    qacc_warmstart: jax.Array
    sensordata: jax.Array
    variant: jax.Array


def float_dtype():
    """JAX's default float: float32, or float64 under ``jax_enable_x64`` (parity checks)."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def initial_state(model: mujoco.MjModel) -> PhysicsState:
    """The model's default state (``qpos0``, zero velocity, body-defined mocap poses)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    f = float_dtype()
    return PhysicsState(
        qpos=jnp.asarray(data.qpos, f),
        qvel=jnp.asarray(data.qvel, f),
        mocap_pos=jnp.asarray(data.mocap_pos, f),
        mocap_quat=jnp.asarray(data.mocap_quat, f),
        time=jnp.zeros((), f),
        qacc_warmstart=jnp.zeros(model.nv, f),
        sensordata=jnp.asarray(data.sensordata, f),
        variant=jnp.zeros((), jnp.int32),
    )


class NativeBackend:
    """MuJoCo C inside the XLA program via a batched host callback.

    Args:
      model: the compiled model (options already applied).
      substeps: physics steps per ``step`` call.
      nthread: rollout threads (0 = ``os.cpu_count()``).
      models: optional model variants (same sizes, e.g. other object scales or frictions);
        each batch element runs on ``models[state.variant]``.
    """

    name = "native"
    differentiable = False

    def __init__(self, model: mujoco.MjModel, substeps: int, nthread: int = 0,
                 models: Sequence[mujoco.MjModel] | None = None):
        self.model = model
        self.substeps = int(substeps)
        self.nthread = int(nthread) or (os.cpu_count() or 1)
        self.models = list(models) if models else None
        self._datas_cache = None  # host objects, only touched on the host physics thread
        self.state_size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        expected = 1 + model.nq + model.nv
        # Mocap poses are user inputs in MuJoCo's state taxonomy: they travel with the controls.
        self.control_spec = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
                                | mujoco.mjtState.mjSTATE_MOCAP_QUAT)
        if model.na or model.nplugin or model.neq or model.nuserdata or self.state_size != expected:
            raise ValueError(
                "native backend supports models without activations, plugins, equalities "
                f"and userdata (state size {self.state_size}, expected {expected})"
            )

    # ----- host side -------------------------------------------------------------------
    def _datas(self) -> list[mujoco.MjData]:
        if self._datas_cache is None:
            self._datas_cache = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        return self._datas_cache

    def _runner(self):
        # One thread pool per process and thread count, shared by every env: all host physics
        # runs on the single host thread, so envs never use a pool at the same time.
        pool = _ROLLOUT_POOLS.get(self.nthread)
        if pool is None:
            from mujoco import rollout

            pool = _ROLLOUT_POOLS[self.nthread] = rollout.Rollout(nthread=self.nthread)
        return pool

    def _unpack(self, state):
        m = self.model
        return state[:, 0], state[:, 1:1 + m.nq], state[:, 1 + m.nq:1 + m.nq + m.nv]

    def _models_for(self, variant: np.ndarray):
        if self.models is None:
            return self.model
        return [self.models[int(v)] for v in np.asarray(variant).reshape(-1)]

    def _host_step(self, dtype, qpos, qvel, mocap_pos, mocap_quat, time, ctrl, variant):
        # Callbacks may receive jax Arrays: copy to numpy before MuJoCo reads them.
        qpos, qvel, mocap_pos, mocap_quat, time, ctrl = (
            np.asarray(x, np.float64) for x in (qpos, qvel, mocap_pos, mocap_quat, time, ctrl))
        batch_shape = np.broadcast_shapes(qpos.shape[:-1], ctrl.shape[:-1])
        n = int(np.prod(batch_shape, dtype=int))
        # explicit batch size: reshape(-1, 0, 3) is ambiguous for models without mocap bodies
        flat = lambda x, *tail: np.broadcast_to(x, batch_shape + x.shape[len(x.shape) - len(tail):]).reshape(n, *tail)
        m = self.model
        mp, mq = flat(mocap_pos, m.nmocap, 3), flat(mocap_quat, m.nmocap, 4)
        state0 = np.concatenate([flat(time[..., None], 1), flat(qpos, m.nq), flat(qvel, m.nv)], 1)
        user = np.concatenate([flat(ctrl, m.nu), mp.reshape(n, -1), mq.reshape(n, -1)], 1)
        control = np.repeat(user.astype(np.float64)[:, None, :], self.substeps, axis=1)
        state, sensordata = self._runner().rollout(
            self._models_for(np.broadcast_to(variant, batch_shape)), self._datas(),
            state0.astype(np.float64), control,
            control_spec=self.control_spec,
        )
        t, q, v = self._unpack(state[:, -1])
        # (no JAX calls on the host side: they would deadlock against the running program)
        f32 = lambda x, *tail: np.asarray(x, dtype).reshape(batch_shape + tail)
        return (f32(q, m.nq), f32(v, m.nv), f32(mp, m.nmocap, 3), f32(mq, m.nmocap, 4), f32(t),
                f32(sensordata[:, -1], m.nsensordata))

    def _host_forward(self, dtype, qpos, qvel, mocap_pos, mocap_quat, variant):
        qpos, qvel, mocap_pos, mocap_quat = (
            np.asarray(x, np.float64) for x in (qpos, qvel, mocap_pos, mocap_quat))
        m = self.model
        batch_shape = qpos.shape[:-1]
        n = int(np.prod(batch_shape, dtype=int))
        qpos_f = qpos.reshape(n, m.nq)
        qvel_f = np.broadcast_to(qvel, batch_shape + (m.nv,)).reshape(n, m.nv)
        mp = np.broadcast_to(mocap_pos, batch_shape + (m.nmocap, 3)).reshape(n, m.nmocap, 3)
        mq = np.broadcast_to(mocap_quat, batch_shape + (m.nmocap, 4)).reshape(n, m.nmocap, 4)
        out = np.zeros((qpos_f.shape[0], m.nsensordata), dtype)
        models = self._models_for(np.broadcast_to(variant, batch_shape))

        def run(data, rows):
            for i in rows:
                mi = models if isinstance(models, mujoco.MjModel) else models[i]
                data.qpos[:] = qpos_f[i]
                data.qvel[:] = qvel_f[i]
                data.mocap_pos[:] = mp[i]
                data.mocap_quat[:] = mq[i]
                data.qacc_warmstart[:] = 0.0  # each state's sensors its own, whatever ran before
                mujoco.mj_forward(mi, data)
                out[i] = data.sensordata

        # mj_forward releases the GIL, so chunks run in parallel: the sensors of 33 translated
        # demos x 400 states took 1.9-2.4 s against 3.5-4.1 s in one loop (2 idle cores)
        chunks = [c for c in np.array_split(np.arange(n), min(self.nthread, max(n // 256, 1))) if c.size]
        if len(chunks) <= 1:  # an empty batch has no chunk
            for rows in chunks:
                run(self._datas()[0], rows)
        else:
            list(_forward_pool(len(chunks)).map(run, self._datas()[:len(chunks)], chunks))
        return out.reshape(batch_shape + (m.nsensordata,))

    # ----- traced side -----------------------------------------------------------------
    def forward(self, state: PhysicsState) -> PhysicsState:
        """Recomputes ``sensordata`` for the current positions (no time advance)."""
        shape = jax.ShapeDtypeStruct(state.qpos.shape[:-1] + (self.model.nsensordata,), float_dtype())
        sensordata = jax.pure_callback(
            functools.partial(_on_host_thread, self._host_forward, np.dtype(float_dtype())), shape,
            state.qpos, state.qvel, state.mocap_pos, state.mocap_quat, state.variant,
            vmap_method="broadcast_all",
        )
        return state.replace(sensordata=sensordata)

    def step(self, state: PhysicsState, ctrl: jax.Array) -> PhysicsState:
        """Advances ``substeps`` physics steps with constant ``ctrl`` ``[nu]``."""
        m = self.model
        b = state.qpos.shape[:-1]
        f32 = lambda *s: jax.ShapeDtypeStruct(b + s, float_dtype())
        shapes = (f32(m.nq), f32(m.nv), f32(m.nmocap, 3), f32(m.nmocap, 4), f32(), f32(m.nsensordata))
        qpos, qvel, mocap_pos, mocap_quat, time, sensordata = jax.pure_callback(
            functools.partial(_on_host_thread, self._host_step, np.dtype(float_dtype())), shapes,
            state.qpos, state.qvel, state.mocap_pos, state.mocap_quat,
            state.time, ctrl.astype(float_dtype()), state.variant, vmap_method="broadcast_all",
        )
        return state.replace(qpos=qpos, qvel=qvel, mocap_pos=mocap_pos, mocap_quat=mocap_quat,
                             time=time, sensordata=sensordata)


class MjxBackend:
    """MuJoCo XLA (JAX implementation): pure, jittable, differentiable.

    Args:
      model: the compiled model (options already applied).
      substeps: physics steps per ``step`` call.
    """

    name = "mjx"
    differentiable = True

    def __init__(self, model: mujoco.MjModel, substeps: int, contact_sensors: Sequence = (),
                 variant_fields: dict | None = None):
        from mujoco import mjx

        self._mjx = mjx
        self.model = model
        self.substeps = int(substeps)
        self.mjx_model = mjx.put_model(model)
        # {mjx.Model field: [num_variants, ...]}: the fields that differ between model
        # variants, selected per batch element by ``state.variant``.
        self.variant_fields = variant_fields or {}
        # (sensordata index, geom mask 1, geom mask 2): MJX has no body-matching contact
        # sensor, so the count of contacts between the two geom sets is computed here.
        self.contact_sensors = [(i, np.asarray(a), np.asarray(b)) for i, a, b in contact_sensors]

    def _sensordata(self, d) -> jax.Array:
        sensordata = d.sensordata
        if self.contact_sensors:
            c = d._impl.contact
            active = c.dist < c.includemargin
            for i, mask1, mask2 in self.contact_sensors:
                g1, g2 = c.geom[:, 0], c.geom[:, 1]
                m1, m2 = jnp.asarray(mask1), jnp.asarray(mask2)
                hit = (m1[g1] & m2[g2]) | (m2[g1] & m1[g2])
                sensordata = sensordata.at[i].set(jnp.sum(active & hit).astype(sensordata.dtype))
        return sensordata

    def _data(self, state: PhysicsState, mjx_model=None):
        mjx = self._mjx
        m = mjx_model if mjx_model is not None else self.mjx_model
        d = mjx.make_data(m)
        return d.replace(
            qpos=state.qpos, qvel=state.qvel, mocap_pos=state.mocap_pos,
            mocap_quat=state.mocap_quat, time=state.time, qacc_warmstart=state.qacc_warmstart,
        )

    def _model(self, state: PhysicsState, mjx_model=None):
        m = mjx_model if mjx_model is not None else self.mjx_model
        if self.variant_fields:
            m = m.replace(**{k: v[state.variant] for k, v in self.variant_fields.items()})
        return m

    def forward(self, state: PhysicsState, mjx_model=None) -> PhysicsState:
        m = self._model(state, mjx_model)
        d = self._mjx.forward(m, self._data(state, m))
        return state.replace(sensordata=self._sensordata(d))

    def step(self, state: PhysicsState, ctrl: jax.Array, mjx_model=None) -> PhysicsState:
        mjx = self._mjx
        m = self._model(state, mjx_model)
        d = self._data(state, m).replace(ctrl=ctrl)

        def body(d, _):
            # Keep the carry's dtypes: under jax_enable_x64 some MJX int32 fields come back int64.
            return jax.tree.map(lambda new, old: new.astype(old.dtype), mjx.step(m, d), d), None

        d, _ = jax.lax.scan(body, d, None, length=self.substeps)
        return state.replace(qpos=d.qpos, qvel=d.qvel, mocap_pos=d.mocap_pos,
                             mocap_quat=d.mocap_quat, time=d.time,
                             qacc_warmstart=d.qacc_warmstart, sensordata=self._sensordata(d))


def make_backend(model: mujoco.MjModel, cfg: PhysicsConfig, **kwargs: Any):
    """Builds the backend named by ``cfg.backend`` for ``model`` (options must be applied)."""
    if cfg.backend == "native":
        return NativeBackend(model, cfg.substeps, cfg.nthread, **kwargs)
    if cfg.backend == "mjx":
        return MjxBackend(model, cfg.substeps, **kwargs)
    raise ValueError(f"unknown physics backend {cfg.backend!r}; valid: {list(BACKENDS)}")
