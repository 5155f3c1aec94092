"""Does a trained relocate policy carry the object to the target it is given?

    python -m benchmarks.bench_target_following results/relocate-mug-dapg-envreplay/policy.npz
    python -m benchmarks.bench_target_following RUN_DIR_A RUN_DIR_B --episodes 100
    python -m benchmarks.bench_target_following POLICY --steps 700          # past the horizon
    python -m benchmarks.bench_target_following ../shared/reference/dexmv_pretrained/relocate-mug.npz \\
        --env relocate-mug                                    # DexMV's released policy

Runs each policy's mean action on the same episodes (one vmapped batch per policy, seed fixed)
and prints, per policy: success at the last step; the fraction of episodes whose object ends
lifted by more than ``--lift`` m; success among those; and, over the lifted episodes, the
least-squares slope and the correlation of the final object position on the target position,
per axis. A policy that follows the target has slopes near 1; one that carries every object to
the same place has slopes near 0, so its successes are the targets that happen to lie there.
Policies are read as ``experiments.evaluate`` reads them (run directory, policy.npz or
checkpoint.npz; the env from the file).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks import print_rows, require_relocate  # noqa: E402
from dexmv_jax import pretrained  # noqa: E402
from dexmv_jax.evaluation import make_evaluate  # noqa: E402
from experiments import evaluate as evaluate_lib  # noqa: E402


def final_positions(env, params: dict, episodes: int, seed: int, steps: int | None = None):
    """``(object [B, 3], target [B, 3], lift [B], success [B], success at the horizon [B])``
    after ``steps`` steps (default: the env's horizon)."""
    evaluate = make_evaluate(env, lambda obs: pretrained.mean_action(params, obs), episodes,
                             steps=steps, report_at=(env.horizon,), with_state=True)
    metrics, state = evaluate(jax.random.PRNGKey(seed))
    # The relocate observation ends with obj - target; the target is the scene's mocap body.
    target = state.physics.mocap_pos[:, 0, :]
    at_horizon = metrics.get(f"success@{env.horizon}", metrics["success"])
    return tuple(np.asarray(x) for x in (state.obs[:, -3:] + target, target, metrics["lift"],
                                         metrics["success"], at_horizon))


def following(obj: np.ndarray, target: np.ndarray, lift: np.ndarray, success: np.ndarray,
              min_lift: float) -> dict:
    """The table's figures from :func:`final_positions`' arrays."""
    lifted = lift > min_lift
    out = {"success": float(success.mean()), "lifted": float(lifted.mean()),
           "success among lifted": float(success[lifted].mean()) if lifted.any() else float("nan")}
    for k, axis in enumerate("xyz"):
        if lifted.sum() >= 3:
            t, o = target[lifted, k], obj[lifted, k]
            out[f"slope {axis}"] = float(np.polyfit(t, o, 1)[0])
            out[f"corr {axis}"] = float(np.corrcoef(t, o)[0, 1])
        else:
            out[f"slope {axis}"] = out[f"corr {axis}"] = float("nan")
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_target_following", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("policies", nargs="+", help="run directories, policy.npz or checkpoint.npz files")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lift", type=float, default=0.05, help="final lift (m) counted as lifted")
    p.add_argument("--env", help="env name, for policy files that name none (DexMV's released ones)")
    p.add_argument("--steps", type=int, default=None,
                   help="episode length (default the env's horizon); longer ones tell a slow carry "
                        "from one that stops short (success at the horizon is reported too)")
    args = p.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        p.error(f"--steps must be >= 1, got {args.steps}")
    rows = {}
    for path in args.policies:
        params, name, env = evaluate_lib.resolve_policy(path, None, args.env)
        require_relocate(name, path)
        *final, at_horizon = final_positions(env, params, args.episodes, args.seed, args.steps)
        rows[path] = following(*final, args.lift)
        if args.steps is not None and args.steps > env.horizon:
            rows[path] = {f"success at step {env.horizon}": float(at_horizon.mean()), **rows[path]}
    print_rows("policy", rows)
    print(f"({args.episodes} deterministic episodes per policy, seed {args.seed}"
          f"{f', {args.steps} steps' if args.steps else ''}; slopes and "
          f"correlations over the episodes whose object ends lifted > {args.lift} m)")
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
