"""Env fidelity: DexMV's released relocate policies in our relocate envs.

Runs each ``../shared/reference/dexmv_pretrained/relocate-<object>.npz`` with its mean action
for N random episodes (DexMV's reset, object scale 0.8, no per-object tuning) and prints the
success rate (|object - target| < 0.1) at steps 100 and 400::

    python -m benchmarks.fidelity_relocate                 # 100 episodes per object
    python -m benchmarks.fidelity_relocate --episodes 20 --objects mug sugar_box
    python -m benchmarks.fidelity_relocate collision=hull --objects mustard_bottle --seed 1
    python -m benchmarks.fidelity_relocate --speed          # native steps/s, noslip 20 vs 0

Env overrides go before ``--objects``. ``--speed`` times the native env (random actions,
batch 256, 100 env steps) with the default noslip 20 and with noslip off, in one process,
reusing ``benchmarks.bench_env``'s rollout and its bare ``mujoco.rollout`` reference.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax

from envs import RELOCATE_OBJECTS

# A faithful port of DexMV's env (reference section 4) reaches these at step 100 / 400.
REFERENCE = {"mug": (0.99, 0.99), "mustard_bottle": (1.00, 1.00), "tomato_soup_can": (1.00, 1.00),
             "large_clamp": (0.99, 0.99), "sugar_box": (0.59, 0.73)}
DEFAULT_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "dexmv_pretrained"


def evaluate_object(obj: str, episodes: int, policy_dir: Path, overrides=(), seed: int = 0,
                    steps: int | None = None) -> dict:
    """Success at step 100 and at the last step of DexMV's released policy for ``obj``.

    Args:
      obj: one of ``RELOCATE_OBJECTS``.
      episodes: parallel episodes (DexMV's reset, one batch).
      policy_dir: folder holding ``relocate-<obj>.npz``.
      overrides: env config overrides (``key.sub=value``).
      seed: PRNG seed of the resets.
      steps: episode length (default the env horizon, 400).

    Returns:
      ``{"success@100", "success@end", "steps", "lift", "seconds"}``: success rates at step
      100 (NaN when ``steps < 100``) and at the last step, the mean final lift (m).
    """
    import envs
    from dexmv_jax import pretrained
    from dexmv_jax.evaluation import make_evaluate

    env = envs.make(f"relocate-{obj}", overrides=list(overrides))
    params = pretrained.load_dexmv_policy(policy_dir / f"relocate-{obj}.npz")
    if pretrained.observation_size(params) != env.observation_size:
        raise ValueError(f"policy expects {pretrained.observation_size(params)}-d observations, "
                         f"env gives {env.observation_size}")
    evaluate = make_evaluate(env, lambda obs: pretrained.mean_action(params, obs), episodes,
                             steps=steps, report_at=(100,))
    t0 = time.perf_counter()
    out = evaluate(jax.random.PRNGKey(seed))
    jax.block_until_ready(out)
    at100 = float(out["success@100"].mean()) if "success@100" in out else float("nan")
    return {"success@100": at100, "success@end": float(out["success"].mean()), "steps": steps or env.horizon,
            "lift": float(out["lift"].mean()), "seconds": time.perf_counter() - t0}


def noslip_speed(obj: str = "mug", batch: int = 256, steps: int = 100, overrides=()) -> list[dict]:
    """Native env steps/s with DexMV's noslip 20 (the default) and with noslip off."""
    import envs
    from benchmarks.bench_env import _timed, bare_rollout, env_rollout_fn

    rows = []
    for noslip in (20, 0):
        env = envs.make(f"relocate-{obj}", overrides=[*overrides, f"physics.noslip_iterations={noslip}"],
                        backend="native")
        run = env_rollout_fn(env, batch, steps)
        _, compile_s, dt = _timed(run, jax.random.PRNGKey(0))
        bare = bare_rollout(env.mj_model, batch, steps, env.cfg.physics.substeps,
                            env.backend.nthread) / env.cfg.physics.substeps
        rows.append({"noslip": noslip, "env_steps_per_s": batch * steps / dt, "bare_env_steps_per_s": bare})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--objects", nargs="+", default=list(RELOCATE_OBJECTS))
    p.add_argument("--policy-dir", type=Path, default=DEFAULT_DIR)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", action="store_true", help="time noslip 20 vs 0 instead (native, batch 256)")
    p.add_argument("overrides", nargs="*", help="env config overrides, e.g. physics.iterations=50")
    args = p.parse_args()
    if args.speed:
        print("| noslip iterations | env steps/s | bare rollout env steps/s |")
        print("|---|---|---|")
        for r in noslip_speed(args.objects[0] if len(args.objects) == 1 else "mug", overrides=args.overrides):
            print(f"| {r['noslip']} | {r['env_steps_per_s']:,.0f} | {r['bare_env_steps_per_s']:,.0f} |")
        return
    print(f"| object | success@100 | success@400 | port@100 | port@400 | seconds |")
    print(f"|---|---|---|---|---|---|")
    for obj in args.objects:
        r = evaluate_object(obj, args.episodes, args.policy_dir, args.overrides, seed=args.seed)
        ref = REFERENCE[obj]
        print(f"| {obj} | {r['success@100']:.2f} | {r['success@end']:.2f} | {ref[0]:.2f} | {ref[1]:.2f} "
              f"| {r['seconds']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
