"""Env fidelity: DexMV's released relocate policies in our relocate envs.

Runs each ``../shared/reference/dexmv_pretrained/relocate-<object>.npz`` with its mean action
for N random episodes (DexMV's reset, object scale 0.8, no per-object tuning) and prints the
success rate (|object - target| < 0.1) at steps 100 and 400::

    python -m benchmarks.fidelity_relocate                 # 100 episodes per object
    python -m benchmarks.fidelity_relocate --episodes 20 --objects mug sugar_box
    python -m benchmarks.fidelity_relocate physics.solver=pgs physics.noslip_iterations=20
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


def evaluate_object(obj: str, episodes: int, policy_dir: Path, overrides=(), seed: int = 0) -> dict:
    """Success at steps 100 and 400 of DexMV's released policy for ``obj`` in our env."""
    import envs
    from dexmv_jax import pretrained
    from dexmv_jax.evaluation import make_evaluate

    env = envs.make(f"relocate-{obj}", overrides=list(overrides))
    params = pretrained.load_dexmv_policy(policy_dir / f"relocate-{obj}.npz")
    if pretrained.observation_size(params) != env.observation_size:
        raise ValueError(f"policy expects {pretrained.observation_size(params)}-d observations, "
                         f"env gives {env.observation_size}")
    evaluate = make_evaluate(env, lambda obs: pretrained.mean_action(params, obs), episodes,
                             report_at=(100,))
    t0 = time.perf_counter()
    out = evaluate(jax.random.PRNGKey(seed))
    jax.block_until_ready(out)
    return {"success@100": float(out["success@100"].mean()), "success@400": float(out["success"].mean()),
            "lift": float(out["lift"].mean()), "seconds": time.perf_counter() - t0}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--objects", nargs="+", default=list(RELOCATE_OBJECTS))
    p.add_argument("--policy-dir", type=Path, default=DEFAULT_DIR)
    p.add_argument("overrides", nargs="*", help="env config overrides, e.g. physics.iterations=50")
    args = p.parse_args()
    print(f"| object | success@100 | success@400 | port@100 | port@400 | seconds |")
    print(f"|---|---|---|---|---|---|")
    for obj in args.objects:
        r = evaluate_object(obj, args.episodes, args.policy_dir, args.overrides)
        ref = REFERENCE[obj]
        print(f"| {obj} | {r['success@100']:.2f} | {r['success@400']:.2f} | {ref[0]:.2f} | {ref[1]:.2f} "
              f"| {r['seconds']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
