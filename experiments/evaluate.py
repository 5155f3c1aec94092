"""Re-evaluate a saved policy in the env it was trained for.

::

    python -m experiments.evaluate runs/relocate-mug-dapg-cpu            # a run directory
    python -m experiments.evaluate results/relocate-mug-dapg/policy.npz --episodes 100 --video
    python -m experiments.evaluate --policy ../shared/reference/dexmv_pretrained/relocate-mug.npz \\
        --env relocate-mug                                                # DexMV's released policies

Runs deterministic (mean-action) episodes and prints a table of the metrics; the last line is
``success=<mean>`` for scripts. A run directory's policy is ``policy.npz`` (written at the end
of training) or, if absent, the first seed of ``checkpoint.npz``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np


def _env_from_config(config_text: str, env_name: str | None):
    import envs
    from dexmv_jax import config as config_lib

    data = json.loads(config_text) if config_text else {}
    name = env_name or (f"{data['task']}-{data['obj']}" if data.get("obj") else data.get("task"))
    if not name:
        raise ValueError("the policy file names no env: pass --env NAME")
    cfg = envs.default_config(name)
    if "env" in data:
        cfg = config_lib.from_dict(cfg, data["env"])
    return name, envs.make_from_config(name, cfg)


def resolve_policy(target: str | None, policy: str | None, env_name: str | None):
    """``(params, env_name, env)`` from a run directory, a policy file, or --policy/--env."""
    from dexmv_jax import pretrained

    path = Path(policy or target)
    if path.is_dir():
        if (path / "policy.npz").exists():
            path = path / "policy.npz"
        elif (path / "checkpoint.npz").exists():
            return _from_checkpoint(path / "checkpoint.npz", path, env_name)
        else:
            raise FileNotFoundError(f"{path} holds neither policy.npz nor checkpoint.npz")
    if path.name == "checkpoint.npz":
        return _from_checkpoint(path, path.parent, env_name)
    params = pretrained.load_dexmv_policy(path)
    meta = pretrained.read_policy_metadata(path)
    if env_name is None and not meta.get("env"):
        raise ValueError(f"{path} names no env (a released DexMV policy?): pass --env NAME")
    config_text = meta.get("config", "")
    if env_name is not None and meta.get("env") and meta["env"] != env_name:
        config_text = ""  # evaluating in another env (generalisation): use its defaults
    name, env = _env_from_config(config_text or json.dumps({"task": env_name or meta["env"]}),
                                 env_name or meta.get("env"))
    return params, name, env


def _from_checkpoint(ckpt: Path, directory: Path, env_name: str | None):
    from dexmv_jax import pretrained

    config_text = (directory / "config.json").read_text() if (directory / "config.json").exists() else ""
    with np.load(ckpt, allow_pickle=False) as f:
        # Train states are saved by their key paths: ".policy[...]" (the state's field), or
        # "['policy'][...]" for a checkpoint of a plain dict.
        prefix = next((p for p in (".policy", "['policy']") if f"{p}['log_std']" in f.files), None)
        if prefix is None:
            raise ValueError(f"{ckpt}: no policy parameters found (no '.policy[...]' arrays)")
        mlp = []
        i = 0
        while f"{prefix}['mlp'][{i}]['w']" in f.files:
            w, b = f[f"{prefix}['mlp'][{i}]['w']"], f[f"{prefix}['mlp'][{i}]['b']"]
            mlp.append({"w": w[0] if w.ndim == 3 else w, "b": b[0] if b.ndim == 2 else b})
            i += 1
        if not mlp:
            raise ValueError(f"{ckpt}: no policy layers found (no '{prefix}['mlp'][0]['w']')")
        log_std = f[f"{prefix}['log_std']"]
        log_std = log_std[0] if log_std.ndim == 2 else log_std
    params = pretrained.from_mlp({"mlp": mlp, "log_std": log_std})
    name, env = _env_from_config(config_text, env_name)
    return params, name, env


def evaluate(params: dict, env, episodes: int, seed: int = 0) -> dict:
    from dexmv_jax import pretrained
    from dexmv_jax.evaluation import make_evaluate, summarize

    if pretrained.observation_size(params) != env.observation_size:
        raise ValueError(f"policy expects {pretrained.observation_size(params)}-d observations, "
                         f"the env gives {env.observation_size}")
    report = (100,) if env.horizon > 100 else ()
    ev = make_evaluate(env, lambda obs: pretrained.mean_action(params, obs), episodes, report_at=report)
    return summarize(ev(jax.random.PRNGKey(seed)))


def main(argv=None) -> float:
    p = argparse.ArgumentParser(prog="python -m experiments.evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("target", nargs="?", help="run directory, policy.npz or checkpoint.npz")
    p.add_argument("--policy", help="a policy file in DexMV's format (e.g. a released one)")
    p.add_argument("--env", help="env name (required for released DexMV policies)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", action="store_true", help="write an mp4 of 2 episodes beside the policy")
    args = p.parse_args(argv)
    if not args.target and not args.policy:
        p.error("give a run directory / policy file, or --policy FILE --env NAME")
    params, name, env = resolve_policy(args.target, args.policy, args.env)
    metrics = evaluate(params, env, args.episodes, args.seed)
    print(f"| {name} | value |\n|---|---|")
    for k in sorted(metrics):
        print(f"| {k} | {metrics[k]:.4f} |")
    if args.video:
        from experiments import runner

        src = Path(args.policy or args.target)
        out = (src if src.is_dir() else src.parent) / f"eval-{name}.mp4"
        runner.write_eval_video(env, params, out, 2)
        print(f"video: {out}")
    print(f"success={metrics['success']:.4f}")
    return metrics["success"]


if __name__ == "__main__":
    main(sys.argv[1:])
