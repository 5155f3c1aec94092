"""End-to-end translation time: 100 synthetic human demos -> a robot-demo dataset.

Run from the project root::

    python -m benchmarks.bench_translate                      # relocate-mug, 100 demos
    python -m benchmarks.bench_translate --objs mug large_clamp --num 100
    python -m benchmarks.bench_translate 'track.retries=()'   # key=value overrides of the translation

``experiments.translate.translate`` runs twice per object in one process (demo seeds 0 and 1):
the first call compiles, the second is the time after compilation that the issue's target
(< 60 s for 100 demos) is about. Each row splits the call into its stages: retargeting (the
batched Gauss-Newton solve), the grasp snap and contact clearing (per frame, MuJoCo C), the
tracked replays (one per gain set, ``track.retries``) and the rest (spline + inverse
dynamics, contact controls, observations). Demo
generation and the replay report are outside the timed span.
"""

from __future__ import annotations

import argparse
import os

from dexmv_jax import config as config_lib
from experiments import translate


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objs", nargs="+", default=["mug"])
    p.add_argument("--num", type=int, default=100)
    p.add_argument("overrides", nargs="*", help="key.sub=value overrides of the translation config")
    args = p.parse_args(argv)
    cfg = config_lib.apply_overrides(translate.default_config(), args.overrides)
    rows = []
    for obj in args.objs:
        for seed, label in ((0, "first call (compiles)"), (1, "after compilation")):
            _, s = translate.translate("relocate", obj, "synthetic", num=args.num, seed=seed, cfg=cfg)
            rows.append({"obj": obj, "call": label, "total": s["total_seconds"],
                         "retarget": s["retarget_seconds"] - s["snap_seconds"],
                         "snap": s["snap_seconds"], "track": s["tracking_seconds"],
                         "rest": s["total_seconds"] - s["retarget_seconds"] - s["tracking_seconds"]})
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\ntranslation of {args.num} synthetic demos per object ({os.cpu_count()} CPUs, load {load:.1f}"
          + (f"; {' '.join(args.overrides)}" if args.overrides else "") + ")")
    print("| object | call | total s | retarget s | snap + clearing s | tracked replays s | actions, obs s "
          "| snap share |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['obj']} | {r['call']} | {r['total']:.1f} | {r['retarget']:.1f} | {r['snap']:.1f} | "
              f"{r['track']:.1f} | {r['rest']:.1f} | {r['snap'] / r['total']:.0%} |")
    return rows


if __name__ == "__main__":
    main()
