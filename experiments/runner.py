"""Runs one experiment end to end: env, demos, training (seeds vmapped), evaluation, outputs."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from dexmv_jax import config as config_lib
from experiments import common


def build_env(cfg: common.ExperimentConfig):
    import envs

    return envs.make_from_config(cfg.env_name, cfg.env)


def obtain_demos(cfg: common.ExperimentConfig, env, directory: Path):
    """Robot demos for the trainer (``None`` for ``trpo``), the first ``demos.limit`` of them.

    A robot-demo ``.npz`` is used as is; human demos (synthetic or a DexMV directory) are
    translated once and cached in the run directory as ``demos.npz``.
    """
    if cfg.algo == "trpo":
        return None
    return limit_demos(_all_demos(cfg, env, directory), cfg.demos.limit, cfg.demos.source)


def limit_demos(demos, limit: int, source: str = ""):
    """The first ``limit`` demos of ``demos`` (all of them for 0).

    Raises:
      ValueError: the dataset holds fewer than ``limit`` demos.
    """
    if limit == 0:
        return demos
    if limit > demos.num_demos:
        raise ValueError(f"demos.limit={limit} but the demos from {source or 'the dataset'} hold only "
                         f"{demos.num_demos}; use demos.limit <= {demos.num_demos} (0: all)")
    return demos.first(limit)


def demo_label(cfg: common.ExperimentConfig) -> str:
    """The demo source as results name it: ``"FILE.npz (first 40)"`` with ``demos.limit=40``."""
    return cfg.demos.source + (f" (first {cfg.demos.limit})" if cfg.demos.limit else "")


def _all_demos(cfg: common.ExperimentConfig, env, directory: Path):
    from algos import demos as demos_lib

    source = cfg.demos.source
    if source.endswith(".npz"):
        return demos_lib.load_demos(source)
    cached = directory / "demos.npz"
    if cached.exists():
        return demos_lib.load_demos(cached)
    from experiments import translate

    t0 = time.perf_counter()
    tcfg = dataclasses.replace(translate.default_config(cfg.demos.objective), start=cfg.demos.start,
                               states=cfg.demos.states, keep=cfg.demos.keep)
    dataset, summary = translate.translate(cfg.task, cfg.obj, source, env=env, num=cfg.demos.num,
                                           noise=cfg.demos.noise, objective=cfg.demos.objective,
                                           seed=cfg.demos.seed, cfg=tcfg)
    translate.save_dataset(cached, dataset)
    print(f"translated {dataset['actions'].shape[0]} demos from {source} in "
          f"{time.perf_counter() - t0:.1f} s -> {cached}", flush=True)
    print(translate.format_summary(summary), flush=True)
    return demos_lib.load_demos(cached)


def run(cfg: common.ExperimentConfig) -> dict:
    """Trains (or resumes) and evaluates; returns the evaluation summary."""
    import algos
    from algos import checkpoint

    directory = common.run_dir(cfg)
    ckpt = directory / "checkpoint.npz"
    # refuse a mismatched resume before the directory's config.json is overwritten
    algos.check_resumable(cfg.train, ckpt, key_prefix="train.")
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "config.json").write_text(config_lib.to_json(cfg))
    env = build_env(cfg)
    demos = obtain_demos(cfg, env, directory)
    start = 0
    if ckpt.exists():
        start = int(np.max(checkpoint.read_metadata(ckpt)["iteration"]))
        print(f"resuming {directory} from iteration {start}", flush=True)
    steps_per_iter = getattr(cfg.train, "num_traj", 0) * env.horizon
    logger = common.MetricsLogger(directory, cfg.train.num_iters, steps_per_iter, start)
    fns = algos.make_train_fns(cfg.train, env, demos, callback=logger)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in cfg.run.seeds])
    t0 = time.perf_counter()
    state, _ = algos.train_resumable(cfg.train, fns, keys, ckpt, chunk_iters=cfg.run.chunk_iters,
                                     batched=True)
    train_seconds = time.perf_counter() - t0
    logger.close()
    common.plot_learning_curve(directory, f"{cfg.env_name} {common.ROW_LABELS.get(cfg.algo, cfg.algo)}")
    summary = evaluate_state(cfg, env, state, directory)
    save_policies(cfg, state, directory)
    summary["train_seconds_this_call"] = train_seconds
    common.write_json(directory / "eval.json", summary)
    metric = common.TASK_METRIC[cfg.task]
    table = common.results_table(
        {cfg.algo: {cfg.obj or cfg.task: common.seed_cell(common.metric_per_seed(summary, metric))}},
        [cfg.obj or cfg.task], percent=metric != "success",
        caption=f"{common.METRIC_LABELS[metric]} over {cfg.run.eval_episodes} deterministic episodes x "
                f"{len(cfg.run.seeds)} seed(s); demos: {demo_label(cfg)} ({cfg.demos.noise})",
    )
    (directory / "results.md").write_text(table + "\n")
    print(table)
    return summary


def save_policies(cfg: common.ExperimentConfig, state, directory: Path) -> None:
    """``policy.npz`` (first seed) and ``policy_seed<k>.npz`` in DexMV's format, for evaluate."""
    from dexmv_jax import pretrained

    text = config_lib.to_json(cfg)
    for i, seed in enumerate(cfg.run.seeds):
        params = jax.tree.map(lambda x: x[i], state.policy)
        pretrained.save_policy(directory / f"policy_seed{seed}.npz", params, env=cfg.env_name, config_json=text)
        if i == 0:
            pretrained.save_policy(directory / "policy.npz", params, env=cfg.env_name, config_json=text)


def policy_fn(params: dict):
    """Mean action of a policy in DexMV's layout (``dexmv_jax.pretrained``)."""
    from dexmv_jax import pretrained

    return lambda obs: pretrained.mean_action(params, obs)


def evaluate_state(cfg: common.ExperimentConfig, env, state, directory: Path) -> dict:
    """100 deterministic episodes per seed with the final policy (and an mp4)."""
    from dexmv_jax.evaluation import make_evaluate

    per_seed = []
    metric_means: dict[str, list[float]] = {}
    n_seeds = len(cfg.run.seeds)
    from dexmv_jax import pretrained

    for i in range(n_seeds):
        params = pretrained.from_mlp(jax.tree.map(lambda x: x[i], state.policy))
        ev = make_evaluate(env, policy_fn(params), cfg.run.eval_episodes)
        out = ev(jax.random.PRNGKey(10_000 + cfg.run.seeds[i]))
        per_seed.append(float(np.mean(np.asarray(out["success"]))))
        for k, v in out.items():
            metric_means.setdefault(k, []).append(float(np.mean(np.asarray(v))))
    summary = {
        "env": cfg.env_name, "algo": cfg.algo, "preset": cfg.preset, "seeds": list(cfg.run.seeds),
        "episodes_per_seed": cfg.run.eval_episodes, "success_per_seed": per_seed,
        "success_mean": float(np.mean(per_seed)), "success_std": float(np.std(per_seed)),
        "metrics": {k: float(np.mean(v)) for k, v in metric_means.items()},
        "metrics_per_seed": metric_means,
        "iterations": int(np.max(np.asarray(state.iteration))),
        "demos": demo_label(cfg),
    }
    if cfg.run.video and cfg.run.video_episodes > 0:
        try:
            params = pretrained.from_mlp(jax.tree.map(lambda x: x[0], state.policy))
            summary["video"] = str(write_eval_video(env, params, directory / "eval.mp4",
                                                    cfg.run.video_episodes))
        except Exception as e:  # rendering needs an OpenGL context; training results stand
            summary["video_error"] = f"{type(e).__name__}: {e}"
            print(f"video skipped: {summary['video_error']}")
    return summary


def write_eval_video(env, policy_params: dict, path: Path, episodes: int) -> Path:
    """An mp4 of ``episodes`` deterministic episodes (policy in DexMV's layout)."""
    from envs import render as render_lib

    render_lib.ensure_gl_backend()
    act = policy_fn(policy_params)

    @jax.jit
    def episode(key):
        state = env.reset(key)

        def body(state, _):
            state = env.step(state, act(state.obs))
            return state, state.physics

        return jax.lax.scan(body, state, None, length=env.horizon)[1]

    frames = []
    for k in range(episodes):
        physics = episode(jax.random.PRNGKey(20_000 + k))
        sub = jax.tree.map(lambda x: np.asarray(x)[::4], physics)
        frames.append(env.unwrapped.render(sub, width=320, height=240))
    control_hz = 1.0 / (env.unwrapped.mj_model.opt.timestep * env.unwrapped.cfg.physics.substeps)
    return Path(render_lib.write_video(np.concatenate(frames), str(path), fps=control_hz / 4))
