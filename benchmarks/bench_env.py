"""Env speed: our relocate env (native and MJX backends) against a bare ``mujoco.rollout``.

One env step = 5 physics steps (0.01 s). Everything is measured in one process, so the
ratios compare like with like on the same machine::

    python -m benchmarks.bench_env                       # CPU table (native + MJX)
    python -m benchmarks.bench_env --gpu                 # MJX at batch 1024..8192 (GPU machine)
    python -m benchmarks.bench_env --env relocate-mug --steps 200 --batches 256 1024

The native rows run the full env (obs, reward, success in JAX) inside one jitted
``lax.scan`` of ``jax.vmap(env.step)``; the bare row is ``mujoco.rollout`` of the same
model and batch with the same thread count, stepping the same number of physics steps in
one call (the physical limit of the engine on this machine).
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np


def _timed(fn, *args, repeats: int = 2):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return out, compile_s, best


def env_rollout_fn(env, batch: int, steps: int):
    """A jitted rollout of random actions: ``keys [batch] -> rewards [steps, batch]``."""

    @jax.jit
    def run(key):
        k_reset, k_act = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k_reset, batch))

        def body(state, k):
            action = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
            state = jax.vmap(env.step)(state, action)
            return state, state.reward

        return jax.lax.scan(body, state, jax.random.split(k_act, steps))[1]

    return run


def bare_rollout(model, batch: int, steps: int, substeps: int, nthread: int, repeats: int = 1) -> float:
    """Physics steps/s of ``mujoco.rollout`` alone (same model, batch and threads; best of repeats)."""
    import mujoco
    from mujoco import rollout

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    state0 = np.zeros((batch, mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    full = np.empty(state0.shape[1])
    mujoco.mj_getState(model, data, full, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state0[:] = full
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    ctrl = lo + (hi - lo) * rng.random((batch, steps, model.nu))
    control = np.repeat(ctrl, substeps, axis=1)
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with rollout.Rollout(nthread=nthread) as r:
        r.rollout(model, datas, state0, control[:, :substeps])  # warm up the pool
        dt = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            r.rollout(model, datas, state0, control)
            dt = min(dt, time.perf_counter() - t0)
    return batch * steps * substeps / dt


def main() -> None:
    import envs

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="relocate-mug")
    p.add_argument("--steps", type=int, default=100, help="env steps per measured rollout")
    p.add_argument("--batches", type=int, nargs="+", default=[256, 1024])
    p.add_argument("--mjx-batches", type=int, nargs="+", default=[1, 64, 512])
    p.add_argument("--mjx-steps", type=int, default=10)
    p.add_argument("--no-mjx", action="store_true")
    p.add_argument("--repeats", type=int, default=3, help="interleaved repeats (best of each)")
    p.add_argument("overrides", nargs="*", help="env config overrides, e.g. physics.noslip_iterations=0")
    p.add_argument("--gpu", action="store_true", help="MJX only, batches 1024..8192")
    args = p.parse_args()
    nthread = os.cpu_count() or 1
    rows = []
    print(f"devices: {jax.devices()}  cpu cores: {nthread}")
    if not args.gpu:
        env = envs.make(args.env, backend="native", overrides=args.overrides)
        substeps = env.cfg.physics.substeps
        for batch in args.batches:
            run = env_rollout_fn(env, batch, args.steps)
            _, compile_s, _ = _timed(run, jax.random.PRNGKey(0), repeats=0)
            # Interleave the two measurements so load changes on a shared machine hit both.
            ours_dt, bare = float("inf"), 0.0
            for _ in range(args.repeats):
                _, _, dt = _timed(run, jax.random.PRNGKey(0), repeats=1)
                ours_dt = min(ours_dt, dt)
                bare = max(bare, bare_rollout(env.mj_model, batch, args.steps, substeps, nthread) / substeps)
            ours = batch * args.steps / ours_dt
            rows.append(("native", batch, ours, bare, ours / bare, compile_s))
    mjx_batches = [1024, 2048, 4096, 8192] if args.gpu else ([] if args.no_mjx else args.mjx_batches)
    if mjx_batches:
        env = envs.make(args.env, backend="mjx", overrides=args.overrides)
        for batch in mjx_batches:
            run = env_rollout_fn(env, batch, args.mjx_steps)
            _, compile_s, dt = _timed(run, jax.random.PRNGKey(0), repeats=1)
            rows.append(("mjx", batch, batch * args.mjx_steps / dt, float("nan"), float("nan"), compile_s))
    print(f"\n{args.env} {' '.join(args.overrides)}: env steps/s (1 env step = 5 physics steps of 0.002 s)")
    print(f"| backend | batch | env steps/s | bare rollout env steps/s | ours / bare | first call s (compile + 1 run) |")
    print(f"|---|---|---|---|---|---|")
    for b, n, ours, bare, ratio, c in rows:
        bare_s = "-" if np.isnan(bare) else f"{bare:,.0f}"
        ratio_s = "-" if np.isnan(ratio) else f"{ratio:.2f}"
        print(f"| {b} | {n} | {ours:,.0f} | {bare_s} | {ratio_s} | {c:.1f} |")


if __name__ == "__main__":
    main()
