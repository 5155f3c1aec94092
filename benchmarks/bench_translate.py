"""End-to-end translation time: 100 synthetic human demos -> a robot-demo dataset.

Run from the project root::

    python -m benchmarks.bench_translate                      # relocate-mug, 100 demos
    python -m benchmarks.bench_translate --objs mug large_clamp --num 100

``experiments.translate.translate`` runs twice per object in one process (demo seeds 0 and 1):
the first call compiles, the second is the time after compilation that the issue's target
(< 60 s for 100 demos) is about. Each row splits the call into its stages: retargeting (the
batched Gauss-Newton solve), the grasp snap and contact clearing (per frame, MuJoCo C), and
the rest (spline + inverse dynamics, contact controls, tracked replay, observations). Demo
generation and the replay report are outside the timed span.
"""

from __future__ import annotations

import argparse
import os

from experiments import translate


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objs", nargs="+", default=["mug"])
    p.add_argument("--num", type=int, default=100)
    args = p.parse_args(argv)
    rows = []
    for obj in args.objs:
        for seed, label in ((0, "first call (compiles)"), (1, "after compilation")):
            _, s = translate.translate("relocate", obj, "synthetic", num=args.num, seed=seed)
            rows.append({"obj": obj, "call": label, "total": s["total_seconds"],
                         "retarget": s["retarget_seconds"] - s["snap_seconds"],
                         "snap": s["snap_seconds"],
                         "rest": s["total_seconds"] - s["retarget_seconds"]})
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\ntranslation of {args.num} synthetic demos per object ({os.cpu_count()} CPUs, load {load:.1f})")
    print("| object | call | total s | retarget s | snap + clearing s | actions, tracking, obs s | snap share |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['obj']} | {r['call']} | {r['total']:.1f} | {r['retarget']:.1f} | {r['snap']:.1f} | "
              f"{r['rest']:.1f} | {r['snap'] / r['total']:.0%} |")
    return rows


if __name__ == "__main__":
    main()
