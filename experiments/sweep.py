"""A grid of experiments (objects x algorithms x seeds) and the paper's table of the results.

::

    python -m experiments.sweep --objs mug tomato_soup_can --algos dapg trpo --seeds 0 1 2
    python -m experiments.sweep --objs mug --algos dapg --seeds 0 1 --preset smoke train.num_iters=4
    python -m experiments.sweep --objs mug tomato_soup_can --algos dapg trpo --aggregate-only
    python -m experiments.sweep --task pour_place --algos soil dapg trpo --seeds 0 1

Seeds of one (object, algorithm) cell run vmapped in one XLA program; cells run one after the
other, each in its own run directory (so a killed sweep resumes cell by cell). The aggregate,
mean +- std over seeds of the final success rate (pour and place inside: of the task score in
%, as the paper reports them), is written to ``<out>/sweep-<task>-<preset>.md`` in the paper's
layout (rows SOIL, GAIL+, DAPG, RL; columns the objects, or pour and place inside).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from envs import RELOCATE_OBJECTS
from experiments import common


def aggregate(run_dirs: dict[tuple[str, str], Path], columns, metric: str = "success",
              caption: str = "") -> str:
    """The paper's table from the runs' ``eval.json``: ``run_dirs`` maps (column, algo) to a run
    directory (columns: relocate objects, or the tasks pour / place_inside); cells whose run has
    not finished are left out."""
    rows: dict[str, dict[str, tuple[float, float, int]]] = {}
    for (col, algo), directory in run_dirs.items():
        path = directory / "eval.json"
        if not path.exists():
            continue
        ev = json.loads(path.read_text())
        rows.setdefault(algo, {})[col] = common.seed_cell(common.metric_per_seed(ev, metric))
    return common.results_table(rows, list(columns), caption=caption, percent=metric != "success")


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
    p.add_argument("overrides", nargs="*", help="key.sub=value overrides for every cell")
    args = p.parse_args(argv)
    run_dirs = {}
    cells = ([("relocate", obj) for obj in args.objs] if args.task == "relocate"
             else [("pour", None), ("place_inside", None)])
    for task, obj in cells:
        for algo in args.algos:
            ov = [f"run.out_dir={args.out}", f"run.seeds={tuple(args.seeds)}"]
            if args.demos:
                ov.append(f"demos.source={args.demos}")
            cfg = common.make_config(task, obj, algo, args.preset, ov + list(args.overrides))
            run_dirs[(obj or task, algo)] = common.run_dir(cfg)
            if not args.aggregate_only:
                from experiments import runner

                print(f"=== {cfg.env_name} {algo} seeds {args.seeds} ({args.preset})", flush=True)
                runner.run(cfg)
    metric = common.TASK_METRIC[cells[0][0]]
    caption = (f"{args.task}: {common.METRIC_LABELS[metric]}, mean ± std "
               f"over seeds (number of seeds), preset {args.preset}; each seed evaluated on its "
               f"run's deterministic episodes")
    columns = [obj or task for task, obj in cells]
    table = aggregate(run_dirs, columns, metric, caption)
    out = Path(args.out) / f"sweep-{args.task}-{args.preset}.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(table + "\n")
    print(table)
    return table


if __name__ == "__main__":
    main(sys.argv[1:])
