"""A grid of experiments (objects x algorithms x seeds) and the paper's table of the results.

::

    python -m experiments.sweep --objs mug tomato_soup_can --algos dapg trpo --seeds 0 1 2
    python -m experiments.sweep --objs mug --algos dapg --seeds 0 1 --preset smoke train.num_iters=4
    python -m experiments.sweep --objs mug tomato_soup_can --algos dapg trpo --aggregate-only

Seeds of one (object, algorithm) cell run vmapped in one XLA program; cells run one after the
other, each in its own run directory (so a killed sweep resumes cell by cell). The aggregate,
mean +- std over seeds of the final success rate, is written to ``<out>/sweep-<preset>.md`` in
the paper's layout (rows SOIL, GAIL+, DAPG, RL; columns the objects).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from envs import RELOCATE_OBJECTS
from experiments import common


def aggregate(run_dirs: dict[tuple[str, str], Path], objs, caption: str = "") -> str:
    rows: dict[str, dict[str, tuple[float, float, int]]] = {}
    for (obj, algo), directory in run_dirs.items():
        path = directory / "eval.json"
        if not path.exists():
            continue
        ev = json.loads(path.read_text())
        per_seed = np.asarray(ev["success_per_seed"], float)
        rows.setdefault(algo, {})[obj] = (float(per_seed.mean()), float(per_seed.std()), len(per_seed))
    return common.results_table(rows, list(objs), caption=caption)


def main(argv=None) -> str:
    import algos

    p = argparse.ArgumentParser(prog="python -m experiments.sweep", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="relocate", choices=["relocate"])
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
    for obj in args.objs:
        for algo in args.algos:
            ov = [f"run.out_dir={args.out}", f"run.seeds={tuple(args.seeds)}"]
            if args.demos:
                ov.append(f"demos.source={args.demos}")
            cfg = common.make_config(args.task, obj, algo, args.preset, ov + list(args.overrides))
            run_dirs[(obj, algo)] = common.run_dir(cfg)
            if not args.aggregate_only:
                from experiments import runner

                print(f"=== {cfg.env_name} {algo} seeds {args.seeds} ({args.preset})", flush=True)
                runner.run(cfg)
    caption = (f"{args.task}: success rate, mean ± std over seeds (number of seeds), "
               f"preset {args.preset}; each seed evaluated on its run's deterministic episodes")
    table = aggregate(run_dirs, args.objs, caption)
    out = Path(args.out) / f"sweep-{args.task}-{args.preset}.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(table + "\n")
    print(table)
    return table


if __name__ == "__main__":
    main(sys.argv[1:])
