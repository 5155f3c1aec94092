"""Plot a human demo to PNG.

    python -m experiments.plot_demo SOURCE --out FILE.png [--frames 5] [--index 0] [--seed 0]
        [--noise 2cam_post] [--fps 30] [--side right] [key.sub=value ...]

SOURCE is one of:
  * a DexMV sequence directory (``hand_pose/``, ``object_pose/``);
  * a keypoint track ``.pkl`` / ``.npy`` (list of [21, 3] frames, OpenPose order);
  * a file in the project's demo format (``.npz`` written by ``dexmv_jax.human.save``);
  * ``synthetic:<task>:<object>`` (e.g. ``synthetic:relocate:mug``).

Overrides (``key=value``) set DexMV loader options for a DexMV directory (e.g.
``skip_first=0``) or generator options for a synthetic source (e.g. ``fps=30``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dexmv_jax import config
from dexmv_jax.human import data, dexmv_format, io, keypoints, plot, synthetic


def load_source(source: str, args: argparse.Namespace) -> data.HumanDemo:
    if source.startswith("synthetic:"):
        parts = source.split(":")
        if len(parts) != 3:
            raise SystemExit(f"synthetic source must be synthetic:<task>:<object>, got {source!r}")
        import jax

        _, task, obj = parts
        cfg = config.apply_overrides(synthetic.default_config(), args.overrides)
        return synthetic.generate(task, obj, 1, jax.random.PRNGKey(args.seed), noise=args.noise, cfg=cfg)
    path = Path(source)
    if not path.exists():
        raise SystemExit(f"{source}: no such file or directory")
    if path.is_dir():
        cfg = config.apply_overrides(dexmv_format.default_config(), args.overrides)
        return dexmv_format.load_dexmv_dir(path, cfg)
    if args.overrides:
        raise SystemExit(f"overrides {args.overrides} only apply to DexMV directories and synthetic sources")
    if path.suffix == ".npz":
        demo = io.load(path)
        if demo.batch_shape:
            demo = data.index(demo, args.index)
        return demo
    return keypoints.load_keypoint_track(path, fps=args.fps, side=args.side)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--frames", type=int, default=5, help="hand skeletons drawn")
    p.add_argument("--index", type=int, default=0, help="which demo of a batch file")
    p.add_argument("--seed", type=int, default=0, help="synthetic sources: PRNG seed")
    p.add_argument("--noise", default="2cam_post", help="synthetic sources: noise preset")
    p.add_argument("--fps", type=float, default=30.0, help="keypoint tracks: frame rate")
    p.add_argument("--side", default="right", choices=("right", "left"), help="keypoint tracks: hand")
    p.add_argument("overrides", nargs="*", help="key=value options (see above)")
    args = p.parse_args(argv)
    try:
        demo = load_source(args.source, args)
    except (ValueError, FileNotFoundError, config.ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    plot.plot_demo(demo, args.out, num_frames=args.frames)
    print(f"wrote {args.out} ({demo.task}, {demo.object_name or 'hand only'}, {demo.num_frames} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
