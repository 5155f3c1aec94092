"""Env fidelity: DexMV's released pour and place-inside policies in our envs.

Runs ``../shared/reference/dexmv_pretrained/pour.npz`` and ``place_inside.npz`` with their
mean action for N random episodes (DexMV's reset distributions, horizon 200) and prints the
task score (pour: fraction of particles in the tank; place inside: fraction of the banana's
volume inside the mug) at the end of the episode, and success (score >= 0.5) at steps 100
and 200::

    python -m benchmarks.fidelity_pour_place                      # 100 episodes per task
    python -m benchmarks.fidelity_pour_place --episodes 30 --tasks pour
    python -m benchmarks.fidelity_pour_place hand_margin=0.03 mug_margin=0.03 --tasks place_inside

Overrides apply to every task given (``physics.*`` to both; task fields only make sense with
one task). A port of DexMV's original envs to MuJoCo 4.0.1 (reference section 4) reached a
mean score of 0.47 on pour (30 episodes) and 0 on place inside.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np

TASKS = ("pour", "place_inside")
POLICY_FILES = {"pour": "pour.npz", "place_inside": "place_inside.npz"}
# The port of DexMV's original envs to MuJoCo 4.0.1 (reference section 4): mean score.
PORT_SCORE = {"pour": 0.47, "place_inside": 0.0}
# The paper's DAPG result (its released policies are DAPG policies): score in %.
PAPER_DAPG = {"pour": 27.2, "place_inside": 31.3}
DEFAULT_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "dexmv_pretrained"


def evaluate_task(task: str, episodes: int, policy_dir: Path, overrides=(), seed: int = 0) -> dict:
    """Mean score, success and return of DexMV's released policy for ``task`` in our env."""
    import envs
    from dexmv_jax import pretrained
    from dexmv_jax.evaluation import make_evaluate

    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid: {list(TASKS)}")
    env = envs.make(task, overrides=list(overrides))
    params = pretrained.load_dexmv_policy(policy_dir / POLICY_FILES[task])
    if pretrained.observation_size(params) != env.observation_size:
        raise ValueError(f"policy expects {pretrained.observation_size(params)}-d observations, "
                         f"env gives {env.observation_size}")
    policy = lambda obs: pretrained.mean_action(params, obs)  # noqa: E731
    half = env.horizon // 2
    evaluate = make_evaluate(env, policy, episodes, report_at=(half,))
    t0 = time.perf_counter()
    out = evaluate(jax.random.PRNGKey(seed))
    jax.block_until_ready(out)
    score = np.asarray(out["score"])
    return {
        "success@half": float(np.mean(out[f"success@{half}"])),
        "score": float(score.mean()),
        "score_se": float(score.std(ddof=1) / np.sqrt(len(score))) if len(score) > 1 else float("nan"),
        "success": float(np.mean(out["success"])),
        "return": float(np.mean(out["return"])),
        "contact": float(np.mean(out["contact"])),
        "seconds": time.perf_counter() - t0,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    p.add_argument("--policy-dir", type=Path, default=DEFAULT_DIR)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("overrides", nargs="*", help="env config overrides, e.g. physics.solver=pgs")
    args = p.parse_args()
    print(f"episodes per task: {args.episodes}; overrides: {args.overrides or 'none'}")
    print("| task | score@200 (+-SE) | success@100 | success@200 | return | contact@200 "
          "| port score | paper DAPG % | seconds |")
    print("|---|---|---|---|---|---|---|---|---|")
    for task in args.tasks:
        r = evaluate_task(task, args.episodes, args.policy_dir, args.overrides, args.seed)
        print(f"| {task} | {r['score']:.3f} +- {r['score_se']:.3f} | {r['success@half']:.2f} "
              f"| {r['success']:.2f} | {r['return']:.0f} | {r['contact']:.2f} "
              f"| {PORT_SCORE[task]:.2f} | {PAPER_DAPG[task]:.1f} | {r['seconds']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
