"""DexMV relocate: ``python -m experiments.relocate --obj mug [--algo dapg] [--preset cpu] [key=value ...]``.

Builds the env, obtains demos (translated from synthetic human demos by default), trains with
seeds vmapped in one XLA program, evaluates 100 deterministic episodes per seed and writes a run
directory (``runs/relocate-<obj>-<algo>-<preset>/``): config.json, metrics CSVs, TensorBoard
logs, learning_curve.png, checkpoint.npz (rerunning the command resumes), eval.json,
results.md and eval.mp4.

Examples::

    python -m experiments.relocate --obj mug
    python -m experiments.relocate --obj tomato_soup_can --algo trpo --seeds 0 1 2
    python -m experiments.relocate --obj mug --preset smoke train.num_iters=3 env.object_scale=0.9
"""

from __future__ import annotations

import argparse
import sys

from envs import RELOCATE_OBJECTS
from experiments import common


def main(argv=None, task: str = "relocate", doc: str | None = None) -> dict:
    """Parses the command line of ``experiments.<task>``, then trains and evaluates."""
    p = argparse.ArgumentParser(prog=f"python -m experiments.{task}", description=doc or __doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    if task == "relocate":
        p.add_argument("--obj", required=True, choices=list(RELOCATE_OBJECTS))
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    common.add_common_args(p)
    args = p.parse_args(argv)
    obj = getattr(args, "obj", "")
    cfg = common.make_config(task, obj, args.algo, args.preset, common.overrides_from_args(args))
    if args.print_config:
        from dexmv_jax.config import to_json

        print(to_json(cfg))
        return {}
    from experiments import runner

    return runner.run(cfg)


if __name__ == "__main__":
    main(sys.argv[1:])
