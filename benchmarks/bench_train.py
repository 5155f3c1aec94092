"""Training throughput of the trainers: env steps per second including the updates, and the
share of each iteration spent in physics, in the rest of the rollout and in the updates.

    python -m benchmarks.bench_train --env relocate-mug --algo trpo,dapg,soil,gail --num-traj 200
    python -m benchmarks.bench_train --env toy-pointmass --num-traj 64 --iters 5

For each algorithm it times, as separately compiled programs on the same env batch:

- physics: ``num_traj x horizon`` vmapped ``env.step`` calls in a ``lax.scan`` (random actions);
- rollout: the same with the policy sampling actions (what one iteration collects);
- iteration: one full training iteration (rollout, GAE, the algorithm's term, natural-gradient
  step, value fit), the jitted ``TrainFns.step``.

update = iteration - rollout. Times are medians over ``--iters`` repetitions after one warm-up
call (compile time is reported separately). Trainers that need demos get ``--demos`` (a demo
``.npz``) or, for timing only, ``--num-demos`` episodes of random actions from the env itself
(the scripted expert for toy envs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Sequence

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import algos  # noqa: E402
from algos import rollout  # noqa: E402
from algos.demos import load_demos  # noqa: E402
from benchmarks.bench_env import env_rollout_fn  # noqa: E402
from dexmv_jax.config import apply_overrides  # noqa: E402
from envs import toy  # noqa: E402


def make_env(name: str, overrides: Sequence[str] = ()) -> Any:
    """A toy env (``toy.ENVS``) or a registered DexMV env (``envs.make``)."""
    if name in toy.ENVS:
        return toy.make(name, **dict(_parse_kv(o) for o in overrides))
    import envs

    return envs.make(name, overrides=list(overrides))


def _parse_kv(text: str) -> tuple[str, Any]:
    key, _, value = text.partition("=")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def random_demos(env: Any, key: jax.Array, num_demos: int) -> dict:
    """Demo-shaped data for timing: the toy expert, else uniform random actions."""
    if hasattr(env, "expert_action"):
        demos, _ = toy.expert_demos(env, key, num_demos)
        return demos
    k_reset, k_act = jax.random.split(key)

    @jax.jit
    def collect(k_reset, k_act):
        state = jax.vmap(env.reset)(jax.random.split(k_reset, num_demos))

        def step(state, k):
            a = jax.random.uniform(k, (num_demos, env.action_size), minval=-1.0, maxval=1.0)
            return jax.vmap(env.step)(state, a), (state.obs, a)

        _, (obs, act) = jax.lax.scan(step, state, jax.random.split(k_act, env.horizon))
        return jnp.swapaxes(obs, 0, 1), jnp.swapaxes(act, 0, 1)

    obs, act = collect(k_reset, k_act)
    return {"observations": obs, "actions": act, "mask": jnp.ones(obs.shape[:2])}


def _time(fn, *args, iters: int) -> tuple[float, float]:
    """(compile + first call seconds, median seconds of ``iters`` further calls)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(iters):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return first, float(np.median(times))


def bench(env: Any, algo: str, num_traj: int, iters: int, demos: Any, overrides: Sequence[str] = ()) -> dict:
    """Times physics, rollout and one iteration of ``algo`` (see the module docstring)."""
    cfg = apply_overrides(algos.default_config(algo), [f"num_traj={num_traj}", "num_iters=1", *overrides])
    fns = algos.make_train_fns(cfg, env, None if algo == "trpo" else demos)
    key = jax.random.key(0)
    state = jax.jit(fns.init)(key)

    physics = env_rollout_fn(env, num_traj, int(env.horizon))
    roll = jax.jit(lambda p, k: rollout.rollout(env, p, k, num_traj).rewards)
    step = jax.jit(fns.step)
    _, t_phys = _time(physics, key, iters=iters)
    _, t_roll = _time(roll, state.policy, key, iters=iters)
    t_compile, t_iter = _time(step, state, iters=iters)
    steps = num_traj * env.horizon
    return {
        "algo": algo,
        "num_traj": num_traj,
        "horizon": int(env.horizon),
        "iteration_s": t_iter,
        "env_steps_per_s": steps / t_iter,
        "physics_steps_per_s": steps / t_phys,
        "physics_share": t_phys / t_iter,
        "policy_in_rollout_share": max(t_roll - t_phys, 0.0) / t_iter,
        "update_share": max(t_iter - t_roll, 0.0) / t_iter,
        "compile_s": t_compile,
    }


def format_table(env_name: str, rows: Sequence[dict]) -> str:
    head = (
        f"| env | algo | traj x T | iteration s | env steps/s (incl. updates) | "
        "env steps/s (physics only) | physics | policy in rollout | updates | compile s |"
    )
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        lines.append(
            f"| {env_name} | {r['algo']} | {r['num_traj']} x {r['horizon']} | {r['iteration_s']:.3f} | "
            f"{r['env_steps_per_s']:,.0f} | {r['physics_steps_per_s']:,.0f} | {100 * r['physics_share']:.0f} % | "
            f"{100 * r['policy_in_rollout_share']:.0f} % | {100 * r['update_share']:.0f} % | {r['compile_s']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="toy-pointmass", help="toy-pointmass or a registered env (relocate-mug)")
    p.add_argument("--algo", default="trpo,dapg,soil,gail", help="comma-separated trainers")
    p.add_argument("--num-traj", type=int, default=200)
    p.add_argument("--iters", type=int, default=3, help="timed repetitions per measurement")
    p.add_argument("--demos", default=None, help="demo .npz (default: generated, for timing only)")
    p.add_argument("--num-demos", type=int, default=25)
    p.add_argument("--env-override", action="append", default=[], help="env config key=value")
    p.add_argument("--override", action="append", default=[], help="trainer config key=value")
    p.add_argument("--json", default=None, help="also write the rows to this file")
    args = p.parse_args(argv)

    env = make_env(args.env, args.env_override)
    names = [a.strip() for a in args.algo.split(",") if a.strip()]
    bad = [a for a in names if a not in algos.ALGOS or a == "bc"]
    if bad:
        raise SystemExit(f"--algo {bad}: choose among {[a for a in algos.ALGOS if a != 'bc']}")
    demos = None
    if any(a != "trpo" for a in names):
        demos = load_demos(args.demos) if args.demos else random_demos(env, jax.random.key(1), args.num_demos)
    rows = [bench(env, a, args.num_traj, args.iters, demos, args.override) for a in names]
    print(f"# training throughput, {jax.devices()[0].platform}, {args.env}")
    print(format_table(args.env, rows), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return rows


if __name__ == "__main__":
    main()
