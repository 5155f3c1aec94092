"""What every experiment entry point shares: configs, presets, run directories, logging.

An experiment is ``(task, obj, algo, preset)`` plus ``key.sub=value`` overrides on one frozen
:class:`ExperimentConfig` (``env.*``, ``train.*``, ``demos.*``, ``run.*``). A run directory
holds the resolved config, metrics (CSV + TensorBoard), checkpoints, the learning curve, the
evaluation JSON, a markdown results table and an mp4 of evaluation episodes. Rerunning the same
command resumes from the last checkpoint.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from dexmv_jax import config as config_lib

PRESETS = ("paper", "cpu", "smoke")

# The paper's row labels for algorithm names (conventions.md).
ROW_LABELS = {"soil": "SOIL", "gail": "GAIL+", "dapg": "DAPG", "trpo": "RL (TRPO)", "bc": "BC"}


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """Where demonstrations come from.

    ``source``: ``"synthetic"`` (human demos from the generator, translated to the robot),
    a DexMV-format directory of human poses (translated), or a robot-demo ``.npz`` written
    by ``experiments.translate`` (used as is). ``start``, ``states`` and ``keep`` are the
    translation's settings of the same names (``experiments.translate`` module docstring):
    where the robot starts, which states the dataset holds, which demos it keeps.
    ``limit``: train on the dataset's first ``limit`` demos only (0: all of them), for the
    number-of-demos ablation; a dataset with fewer is an error, not a smaller run.
    """

    source: str = "synthetic"
    num: int = 100  # human demos translated (``keep`` may keep fewer)
    noise: str = "2cam_post"  # the paper's default pose-estimation setting
    objective: str = "vector"  # retargeting objective: vector | fingertip | position
    seed: int = 0
    start: str = "demo"  # demo | env
    states: str = "reference"  # reference | replay
    keep: str = "all"  # all | lifted | success
    limit: int = 0  # demos trained on (the dataset's first ones); 0: all

    def __post_init__(self):
        from experiments import translate

        translate.check_demo_choices(self, "demos.")
        if self.limit < 0:
            raise ValueError(f"demos.limit must be >= 0 (0: every demo), got {self.limit}")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    out_dir: str = "runs"
    name: str = ""  # default "<env>-<algo>-<preset>"
    seeds: tuple[int, ...] = (0,)
    chunk_iters: int = 10  # iterations per compiled chunk = checkpoint interval
    eval_episodes: int = 100  # final evaluation episodes per seed (deterministic policy)
    video_episodes: int = 2
    video: bool = True


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    task: str
    obj: str
    algo: str
    preset: str
    env: Any
    train: Any
    demos: DemoConfig = DemoConfig()
    run: RunConfig = RunConfig()

    @property
    def env_name(self) -> str:
        return f"{self.task}-{self.obj}" if self.obj else self.task


def preset_overrides(preset: str, algo: str, task: str = "relocate") -> list[str]:
    """Schedules by preset (the same hyperparameters for every object).

    * ``paper``: the reference (200 trajectories x the env horizon per iteration, 2000
      iterations, 20 evaluation episodes each iteration; DAPG lambda0 0.1 / lambda1 0.99,
      SOIL 0.01 / 0.99 from DexMV's example configs).
    * ``cpu``: for a 2-core CPU: 50 trajectories per iteration, 300 iterations, evaluation
      every 10 (6M env steps; sized for 20 minutes from bench_train's ~5,600 env steps/s, a
      DAPG seed measured 36 minutes at 2,600 env steps/s, RESULTS.md); DAPG starts from BC
      pre-training on the demos and steps in demo-normalised coordinates (``trpo.normalize``).
      Measured against that budget: a policy that grasps makes the physics 2-3x dearer
      (benchmarks/bench_contact_cost), so a DAPG seed's 300 iterations took 1 h 50 min beside a
      second run, and DAPG on the mug reaches the paper's level only with
      ``train.num_iters=450`` (two seeds 0.98 and 0.72 against 0.59 and 0.36 at 300,
      RESULTS.md). The preset keeps 300 so that the table's 19 seed-runs stay within a few
      sittings; 450 is the setting for a result.
    * ``smoke``: a minute: a few short iterations, for CI and for checking a set-up.

    ``cpu`` and ``smoke`` run pour without noslip iterations: with 12 particles in the mug,
    noslip 20 makes the pour step 3x slower (benchmarks/bench_env, batch 100: 923 against
    2,819 env steps/s), and DexMV's released pour policy scores the same either way
    (0.523 +- 0.024 against 0.517 +- 0.021 of the particles, BENCHMARKS.md).
    """
    if preset not in PRESETS:
        raise config_lib.ConfigError(f"unknown preset {preset!r}; valid: {list(PRESETS)}")
    env = ["env.physics.noslip_iterations=0"] if task == "pour" and preset != "paper" else []
    if algo == "bc":
        return env + {"paper": [], "cpu": ["train.num_iters=20", "train.eval_every=5"],
                "smoke": ["train.num_iters=2", "train.eval_every=1", "train.eval_episodes=2",
                          "run.eval_episodes=4", "run.chunk_iters=1", "demos.num=4"]}[preset]
    common = {
        "paper": ["train.num_iters=2000", "train.num_traj=200", "train.eval_every=1",
                  "train.eval_episodes=20", "run.chunk_iters=20"],
        "cpu": ["train.num_iters=300", "train.num_traj=50", "train.eval_every=10",
                "train.eval_episodes=20", "run.chunk_iters=10"],
        "smoke": ["train.num_iters=2", "train.num_traj=4", "train.eval_every=1",
                  "train.eval_episodes=2", "run.chunk_iters=1", "run.eval_episodes=4",
                  "demos.num=4", "env.horizon=50"],
    }[preset]
    if algo == "dapg" and preset == "cpu":
        # 1/27 of the paper's samples: start from the BC policy (DAPG's own default, Rajeswaran
        # et al. 2018; DexMV's example config turns it off for its 2000 x 200-trajectory runs),
        # and take the natural-gradient steps in the demos' normalised coordinates, as mjrl's
        # BC-initialised policies do (relocate-mug, 3 seeds: 0.41 against 0.19 success, RESULTS.md)
        common += ["train.dapg.bc_init=true", "train.trpo.normalize=true"]
    if algo == "soil" and preset == "smoke":
        common += ["train.soil.steps=20", "train.soil.buffer_size=10000"]
    if algo == "soil" and preset == "cpu":
        common += ["train.soil.buffer_size=200000"]
    if algo == "gail" and preset == "smoke":
        common += ["train.gail.steps=10"]
    return env + common


def make_config(task: str, obj: str, algo: str, preset: str = "cpu",
                overrides: Sequence[str] = ()) -> ExperimentConfig:
    """Resolves the full experiment config (task defaults, algo defaults, preset, overrides)."""
    import algos
    import envs

    env_name = f"{task}-{obj}" if obj else task
    env_cfg = envs.default_config(env_name)
    train_cfg = algos.default_config(algo)
    if algo == "dapg":
        train_cfg = config_lib.apply_overrides(train_cfg, ["dapg.lambda0=0.1", "dapg.lambda1=0.99"])
    if algo == "soil":
        train_cfg = config_lib.apply_overrides(train_cfg, ["soil.lambda0=0.01", "soil.lambda1=0.99"])
    cfg = ExperimentConfig(task=task, obj=obj, algo=algo, preset=preset, env=env_cfg, train=train_cfg)
    cfg = config_lib.apply_overrides(cfg, preset_overrides(preset, algo, task))
    cfg = config_lib.apply_overrides(cfg, list(overrides))
    for key in ("task", "obj", "algo", "preset"):
        if getattr(cfg, key) != locals()[key]:
            raise config_lib.ConfigError(f"{key} is set by the command line, not by an override")
    _check_schedule(cfg)
    return cfg


def _check_schedule(cfg: ExperimentConfig) -> None:
    """Validates the trainer config and that the checkpoint chunks hold whole evaluation blocks,
    before anything compiles (these errors would otherwise surface after the demos and the env)."""
    import algos

    try:
        algos.validate(cfg.train)
    except ValueError as e:
        raise config_lib.ConfigError(f"train.{e}") from None
    every, chunk = cfg.train.eval_every, cfg.run.chunk_iters
    if chunk <= 0 or chunk % every:
        raise config_lib.ConfigError(
            f"run.chunk_iters ({chunk}) must be a positive multiple of train.eval_every ({every}): "
            f"set train.eval_every to a divisor of run.chunk_iters or run.chunk_iters to a "
            f"multiple of train.eval_every")


def run_dir(cfg: ExperimentConfig) -> Path:
    name = cfg.run.name or f"{cfg.env_name}-{cfg.algo}-{cfg.preset}"
    return Path(cfg.run.out_dir) / name


# ----------------------------------------------------------------------------- CLI


def add_common_args(p: argparse.ArgumentParser, *, algos_default: str = "dapg") -> None:
    import algos

    p.add_argument("--algo", default=algos_default, choices=list(algos.ALGOS))
    p.add_argument("--preset", default="cpu", choices=list(PRESETS))
    p.add_argument("--demos", default=None,
                   help="'synthetic' (default), a DexMV-format human-pose directory, or a robot-demo .npz")
    p.add_argument("--out", default=None, help="run directory root (default runs/)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (vmapped in one program)")
    p.add_argument("overrides", nargs="*", help="key.sub=value config overrides, e.g. train.num_iters=50")


def overrides_from_args(args: argparse.Namespace) -> list[str]:
    out = []
    if args.demos:
        out.append(f"demos.source={args.demos}")
    if args.out:
        out.append(f"run.out_dir={args.out}")
    if args.seeds:
        out.append(f"run.seeds={tuple(args.seeds)}")
    return out + list(args.overrides)


# ----------------------------------------------------------------------------- logging


class MetricsLogger:
    """Streams training metrics to stdout, ``metrics.csv`` and TensorBoard as they arrive.

    Called on the host by the trainer's callback (batched over seeds: values ``[S]``).
    Prints iteration, return, success, env steps/s and the time left. A run resumed at
    ``start_iter`` first drops the CSV rows of iterations ``>= start_iter``: a killed job
    logged them after its last checkpoint, and they are about to be run again.
    """

    def __init__(self, directory: Path, total_iters: int, steps_per_iter: int, start_iter: int = 0):
        self.directory = Path(directory)
        self.total = total_iters
        self.steps_per_iter = steps_per_iter
        self.start_iter = start_iter
        self.t0 = time.perf_counter()
        self.last_iter = start_iter
        self._writer = None
        for kind in ("train", "eval"):
            self._drop_rows_from(self.directory / f"metrics_{kind}.csv", start_iter)

    @staticmethod
    def _drop_rows_from(path: Path, start_iter: int) -> None:
        if not path.exists():
            return
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            header, rows = reader.fieldnames or [], list(reader)
        kept = [r for r in rows if int(float(r["iteration"])) < start_iter]
        if len(kept) < len(rows):
            MetricsLogger._rewrite(path, header, kept)

    @staticmethod
    def _rewrite(path: Path, header: list[str], rows: list[dict]) -> None:
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=header, restval="")
            w.writeheader()
            w.writerows(rows)

    def _tb(self):
        if self._writer is None:
            try:
                from tensorboardX import SummaryWriter

                self._writer = SummaryWriter(str(self.directory / "tensorboard"))
            except Exception as e:  # TensorBoard is a convenience; CSV stays the record
                print(f"tensorboard disabled: {e}", file=sys.stderr)
                self._writer = False
        return self._writer

    def __call__(self, metrics: Mapping[str, np.ndarray]) -> None:
        it = int(np.max(metrics["iteration"]))
        row = {"iteration": it}
        for k, v in metrics.items():
            if k == "iteration":
                continue
            v = np.asarray(v, np.float64)
            row[k] = float(v.mean())
            if v.size > 1:
                row[k + "_std"] = float(v.std())
        self._write_csv(row)
        writer = self._tb()
        if writer:
            for k, v in row.items():
                if k != "iteration":
                    writer.add_scalar(k, v, it)
        if any(k.startswith("eval/") for k in metrics):
            self._print_eval(it, row)
        else:
            self._print_train(it, row)

    def _write_csv(self, row: dict) -> None:
        kind = "eval" if any(k.startswith("eval/") for k in row) else "train"
        path = self.directory / f"metrics_{kind}.csv"
        header = []
        if path.exists():
            with open(path, newline="") as f:
                header = next(csv.reader(f), [])
        added = [k for k in row if k not in header]
        if not added:
            with open(path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=header, restval="").writerow(row)
            return
        # A new file, or a resumed run logging a metric its earlier rows lack: (re)write the
        # file under the widened header, the earlier rows blank in the new columns.
        rows = []
        if header:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
        self._rewrite(path, header + added, rows + [row])

    def _print_train(self, it: int, row: dict) -> None:
        # ``it`` is the 0-based index of the iteration just finished.
        elapsed = time.perf_counter() - self.t0
        done = it + 1 - self.start_iter
        rate = done * self.steps_per_iter / elapsed if elapsed > 0 else 0.0
        left = (self.total - it - 1) * elapsed / done if done else math.nan
        if "train/return" not in row:  # BC: no environment steps, report the fit instead
            losses = "  ".join(f"{k} {v:.5f}" for k, v in row.items() if k.endswith("loss"))
            print(f"iter {it + 1:5d}/{self.total}  {losses}  left {_fmt_time(left)}", flush=True)
            return
        ret = row["train/return"]
        succ = row.get("train/success", math.nan)
        print(f"iter {it + 1:5d}/{self.total}  return {ret:9.2f}  success {succ:5.2f}  "
              f"{rate:8.0f} env steps/s  left {_fmt_time(left)}", flush=True)

    def _print_eval(self, it: int, row: dict) -> None:
        ret = row.get("eval/return", math.nan)
        succ = row.get("eval/success", math.nan)
        print(f"eval {it + 1:5d}  return {ret:9.2f}  success {succ:5.2f}", flush=True)

    def close(self) -> None:
        if self._writer:
            self._writer.close()


def _fmt_time(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "--:--"
    seconds = int(seconds)
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def read_csv(path: Path) -> dict[str, np.ndarray]:
    if not Path(path).exists():
        return {}
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    out = {}
    for k in rows[0]:
        out[k] = np.array([float(r[k]) if r.get(k) not in (None, "") else np.nan for r in rows])
    return out


def plot_learning_curve(directory: Path, title: str) -> Path | None:
    """``learning_curve.png`` from the metrics CSVs (success and return against iteration)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train = read_csv(Path(directory) / "metrics_train.csv")
    ev = read_csv(Path(directory) / "metrics_eval.csv")
    if not train and not ev:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, key, label in ((axes[0], "success", "success rate"), (axes[1], "return", "return")):
        for data, kind, style in ((train, "train", "-"), (ev, "eval", "o-")):
            name = f"{kind}/{key}"
            if data and name in data:
                it = data["iteration"]
                order = np.argsort(it, kind="stable")
                y = data[name][order]
                ax.plot(it[order], y, style, label=f"{kind} (stochastic)" if kind == "train" else "eval (mean action)",
                        markersize=3)
                if name + "_std" in data:
                    s = data[name + "_std"][order]
                    ax.fill_between(it[order], y - s, y + s, alpha=0.2)
        ax.set_xlabel("iteration")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(directory) / "learning_curve.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# The paper's metric per task: relocate reports the success rate; pour and place inside the
# mean final task score in % (particles in the tank, the banana's inside fraction).
TASK_METRIC = {"relocate": "success", "pour": "score", "place_inside": "score"}
METRIC_LABELS = {"success": "success rate", "score": "task score (%)"}


def metric_per_seed(summary: Mapping[str, Any], metric: str) -> list[float]:
    """Per-seed values of ``metric`` ("success" or "score") from a run's ``eval.json`` summary."""
    if metric == "success":
        return list(summary["success_per_seed"])
    per_seed = summary.get("metrics_per_seed", {}).get(metric)
    if per_seed is None:
        raise KeyError(f"eval.json of {summary.get('env')!r} has no per-seed {metric!r} (written before "
                       f"it was recorded): rerun the run's command; it resumes, trains nothing "
                       f"and evaluates again")
    return list(per_seed)


def seed_cell(per_seed: Sequence[float]) -> tuple[float, float, int]:
    """A table cell's ``(mean, std, number of seeds)`` of per-seed values."""
    values = np.asarray(per_seed, float)
    return float(values.mean()), float(values.std()), len(values)


def results_table(rows: Mapping[str, Mapping[str, tuple[float, float, int]]], columns: Sequence[str],
                  *, caption: str = "", percent: bool = False) -> str:
    """A markdown table in the paper's layout: rows algorithms, columns objects (or tasks).

    Args:
      rows: ``{algo: {column: (mean, std, n_seeds)}}``.
      percent: print the values x 100 with one decimal (the paper's pour / place-inside scores).
    """
    order = [a for a in ("soil", "gail", "dapg", "trpo", "bc") if a in rows]
    lines = ["| Model | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for algo in order:
        cells = []
        for col in columns:
            if col in rows[algo]:
                mean, std, n = rows[algo][col]
                cells.append(f"{100 * mean:.1f}±{100 * std:.1f} ({n})" if percent
                             else f"{mean:.2f}±{std:.2f} ({n})")
            else:
                cells.append("-")
        lines.append(f"| {ROW_LABELS.get(algo, algo)} | " + " | ".join(cells) + " |")
    if caption:
        lines.append("")
        lines.append(caption)
    return "\n".join(lines)


def write_json(path: Path, data: Any) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=float))
    os.replace(tmp, path)
