"""A grid of experiments (objects x algorithms x seeds) and the paper's table of the results.

::

    python -m experiments.sweep --objs mug tomato_soup_can --algos dapg trpo --seeds 0 1 2
    python -m experiments.sweep --objs mug --algos dapg --seeds 0 1 --preset smoke train.num_iters=4
    python -m experiments.sweep --objs mug tomato_soup_can --algos dapg trpo --aggregate-only
    python -m experiments.sweep --task pour_place --algos soil dapg trpo --seeds 0 1
    python -m experiments.sweep --objs mug --algos dapg --aggregate-only --runs runs/mug-dapg-seeds12
    python -m experiments.sweep --objs mug --algos dapg --only-runs --runs results/relocate-mug-dapg/eval*.json

Seeds of one (object, algorithm) cell run vmapped in one XLA program; cells run one after the
other, each in its own run directory (so a killed sweep resumes cell by cell). The aggregate,
mean +- std over seeds of the final success rate (pour and place inside: of the task score in
%, as the paper reports them), is written to ``<out>/sweep-<task>-<preset>.md`` in the paper's
layout (rows SOIL, GAIL+, DAPG, RL; columns the objects, or pour and place inside).
``--runs`` adds the seeds of further run directories (say, seeds trained later under another
``run.name``), or of evaluation JSON files copied out of them (``results/<run>/eval*.json``), to the
cells they name (env and algorithm); a seed that two runs of one cell both hold is an error.
``--only-runs`` builds the table from ``--runs`` alone (not from the sweep's own run
directories), as RESULTS.md rebuilds its table from the committed ``results/``::

    python -m experiments.sweep --objs mug --algos dapg --only-runs \
        --runs results/relocate-mug-dapg/eval.json results/relocate-mug-dapg/eval_seeds12.json

``--runs`` takes every word after it, so overrides that follow it come after ``--`` (here the
table of runs extended to 450 iterations)::

    python -m experiments.sweep --objs mug --algos dapg --only-runs \
        --runs results/relocate-mug-dapg-envreplay-norm-s*-450/eval.json -- train.num_iters=450
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Mapping, Sequence

from envs import RELOCATE_OBJECTS
from experiments import common


def aggregate(evals: Mapping[tuple[str, str], Sequence[tuple[Path, dict]]], columns,
              metric: str = "success", caption: str = "") -> str:
    """The paper's table from the runs' evaluations: ``evals`` maps (column, algo) to its runs'
    ``(eval.json path, its contents)`` (columns: relocate objects, or the tasks pour /
    place_inside); the seeds of a cell's runs are pooled; cells without a run are left out."""
    rows: dict[str, dict[str, tuple[float, float, int]]] = {}
    for (col, algo), runs in evals.items():
        per_seed: dict[int, tuple[float, Path]] = {}
        for path, ev in runs:
            values = common.metric_per_seed(ev, metric)
            for seed, value in zip(ev.get("seeds", range(len(values))), values):
                if seed in per_seed:
                    raise ValueError(f"seed {seed} of {col} {algo} is in two runs, {per_seed[seed][1]} and "
                                     f"{path}: pass each seed's run once")
                per_seed[seed] = (value, path)
        if per_seed:
            rows.setdefault(algo, {})[col] = common.seed_cell([per_seed[s][0] for s in sorted(per_seed)])
    return common.results_table(rows, list(columns), caption=caption, percent=metric != "success")


def _eval_path(run: Path) -> Path:
    """A run directory's ``eval.json``, or the evaluation JSON file itself."""
    return run if run.suffix == ".json" else run / "eval.json"


def _extra_run(run: Path, preset: str) -> tuple[Path, dict]:
    """``(path, contents)`` of a ``--runs`` entry's evaluation JSON, checked to name its env, algo
    and preset."""
    path = _eval_path(Path(run))
    if not path.exists():
        if "=" in str(run):  # --runs takes every word after it, overrides included
            raise FileNotFoundError(f"--runs {run}: no such run; a key=value override after --runs is read "
                                    f"as a run: give overrides before every option or after '--' "
                                    f"(... --runs A B -- {run})")
        raise FileNotFoundError(f"--runs {run}: no {path.name} there (the run has not finished, or this "
                                f"is neither a run directory nor an evaluation JSON file)")
    ev = json.loads(path.read_text())
    missing = [k for k in ("env", "algo", "preset") if k not in ev]
    if missing:
        raise ValueError(f"--runs {run}: its {path.name} lacks {missing}")
    if ev["preset"] != preset:
        raise ValueError(f"--runs {run} is a {ev['preset']!r} run; this table is preset {preset!r}")
    return path, ev


def main(argv=None) -> str:
    import algos

    p = argparse.ArgumentParser(prog="python -m experiments.sweep", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="relocate", choices=["relocate", "pour_place"],
                   help="relocate (columns: --objs) or pour_place (columns: pour, place_inside)")
    p.add_argument("--objs", nargs="+", default=list(RELOCATE_OBJECTS), choices=list(RELOCATE_OBJECTS))
    p.add_argument("--algos", nargs="+", default=["soil", "gail", "dapg", "trpo"], choices=list(algos.ALGOS))
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--preset", default="cpu", choices=list(common.PRESETS))
    p.add_argument("--out", default="runs")
    p.add_argument("--demos", default=None, help="demo source for every cell (default synthetic)")
    p.add_argument("--aggregate-only", action="store_true", help="only rebuild the table")
    p.add_argument("--runs", nargs="+", default=[], type=Path,
                   help="further run directories (or their eval JSON files) whose seeds join their cells")
    p.add_argument("--only-runs", action="store_true",
                   help="build the table from --runs alone (implies --aggregate-only)")
    p.add_argument("overrides", nargs="*", help="key.sub=value overrides for every cell (after '--' when they follow --runs)")
    args = p.parse_args(argv)
    if args.only_runs and not args.runs:
        p.error("--only-runs needs --runs")
    args.aggregate_only = args.aggregate_only or args.only_runs
    cells = ([("relocate", obj) for obj in args.objs] if args.task == "relocate"
             else [("pour", None), ("place_inside", None)])
    configs, evals = {}, {}
    for task, obj in cells:
        for algo in args.algos:
            ov = [f"run.out_dir={args.out}", f"run.seeds={tuple(args.seeds)}"]
            if args.demos:
                ov.append(f"demos.source={args.demos}")
            cfg = common.make_config(task, obj, algo, args.preset, ov + list(args.overrides))
            configs[(obj or task, algo)] = cfg
            evals[(obj or task, algo)] = []
    cell_of_env = {(cfg.env_name, cfg.algo): cell for cell, cfg in configs.items()}
    # every entry read (an override mistaken for a run found) before the cells are checked
    extra_runs = [(run, *_extra_run(run, args.preset)) for run in args.runs]
    for run, path, ev in extra_runs:  # checked before any training starts
        cell = cell_of_env.get((ev["env"], ev["algo"]))
        if cell is None:
            raise ValueError(f"--runs {run} is {ev['env']} {ev['algo']}, not a cell of this table "
                             f"(columns {[obj or task for task, obj in cells]}, algos {args.algos})")
        iters = configs[cell].train.num_iters
        if ev.get("iterations", iters) != iters:
            raise ValueError(f"--runs {run} trained {ev['iterations']} iterations; this table's "
                             f"{args.preset!r} schedule is {iters}: leave it out of the table, or "
                             f"make a table of that schedule (... --runs ... -- train.num_iters="
                             f"{ev['iterations']})")
        if not args.aggregate_only:
            again = sorted(set(ev.get("seeds", [])) & set(args.seeds))
            if again:
                raise ValueError(f"--runs {run} already holds seeds {again} of {cell[0]} {cell[1]}, "
                                 f"which this sweep would train again: leave them out of --seeds")
        evals[cell].append((path, ev))
    if not args.aggregate_only:
        from experiments import runner

        for (_, algo), cfg in configs.items():
            print(f"=== {cfg.env_name} {algo} seeds {args.seeds} ({args.preset})", flush=True)
            runner.run(cfg)
    if not args.only_runs:  # the sweep's own runs, those that have finished
        for cell, cfg in configs.items():
            path = _eval_path(common.run_dir(cfg))
            if path.exists():
                evals[cell].insert(0, (path, json.loads(path.read_text())))
    metric = common.TASK_METRIC[cells[0][0]]
    caption = (f"{args.task}: {common.METRIC_LABELS[metric]}, mean ± std "
               f"over seeds (number of seeds), preset {args.preset}; each seed evaluated on its "
               f"run's deterministic episodes")
    columns = [obj or task for task, obj in cells]
    table = aggregate(evals, columns, metric, caption)
    out = Path(args.out) / f"sweep-{args.task}-{args.preset}.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(table + "\n")
    print(table)
    return table


if __name__ == "__main__":
    main(sys.argv[1:])
