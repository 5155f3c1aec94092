"""What a relocate robot-demo dataset holds: the motion statistics that two demo sets can differ in.

    python -m benchmarks.bench_demo_stats runs/tr/mug100-env-replay-success-v3.npz OTHER.npz

For each dataset of ``experiments.translate`` (relocate: the object's free joint after the 30
robot joints in ``qpos``, ``palm - obj`` at ``observations[..., 30:33]``; ``target`` and
``held`` as the translation writes them), over its valid steps, the mean over demos of:

- ``return``: the env reward summed over the demo;
- ``first lift``: the first step with the object 2 cm above its start; ``first near``: the
  first step with it within 0.1 m of the target (the success radius);
- ``final dist (m)``: the object's distance from the target at the demo's last valid step;
- ``lifted path (m)``: how far the object travels while lifted (a carry that shakes the
  object in the hand travels further for the same start and target);
- ``peak speed (m/s)``: the object's largest speed (control rate);
- ``in-hand step (mm)``: the change of ``palm - obj`` per step between two fully held steps
  (0 for an object rigid in a hand that only translates; the hand's rotation adds to it);
- ``arm action``, ``finger action``: mean absolute normalised action;
- ``slope x``, ``slope y``: least-squares slope of the final object position on the target,
  over the demos (1: the demos carry the object to wherever the target is).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from benchmarks import OBJ_ADR, load_dataset, print_rows  # noqa: E402

LIFT = 0.02  # m above the start: lifted
NEAR = 0.1  # m from the target: the success radius
CONTROL_HZ = 100.0


def _first(flags: np.ndarray) -> np.ndarray:
    """``[N]`` first index of each row of ``flags [N, T]`` that is true (``T`` where none is)."""
    return np.where(flags.any(1), flags.argmax(1), flags.shape[1]).astype(float)


def demo_stats(data: dict) -> dict:
    """The statistics of the module docstring for one dataset's arrays (``qpos [N, T, nq]``,
    ``observations [N, T, 39]``, ``actions [N, T, 30]``, ``rewards``/``mask``/``held [N, T]``,
    ``target [N, 3]``)."""
    q, obs, act = (np.asarray(data[k], np.float64) for k in ("qpos", "observations", "actions"))
    rew, held, target = (np.asarray(data[k], np.float64) for k in ("rewards", "held", "target"))
    valid = np.asarray(data["mask"]) > 0
    n = valid.shape[0]
    last = valid.sum(1).astype(int) - 1
    if (last < 1).any():
        raise ValueError(f"demo {int(np.flatnonzero(last < 1)[0])} has fewer than 2 valid steps")
    obj = q[:, :, OBJ_ADR:OBJ_ADR + 3]
    dist = np.linalg.norm(obj - target[:, None], axis=-1)
    lifted = (obj[:, :, 2] - obj[:, :1, 2] > LIFT) & valid
    step = np.linalg.norm(np.diff(obj, axis=1), axis=-1)  # [N, T-1]
    pair = valid[:, 1:] & valid[:, :-1]
    both_held = pair & (held[:, 1:] >= 1.0) & (held[:, :-1] >= 1.0)
    in_hand = np.linalg.norm(np.diff(obs[:, :, 30:33], axis=1), axis=-1)
    final = obj[np.arange(n), last]
    fin_dist = dist[np.arange(n), last]
    row = {
        "demos": float(n),
        "return": float((rew * valid).sum(1).mean()),
        "first lift": float(_first(lifted).mean()),
        "first near": float(_first((dist < NEAR) & valid).mean()),
        "final dist (m)": float(fin_dist.mean()),
        "lifted path (m)": float((step * (lifted[:, 1:] & pair)).sum(1).mean()),
        "peak speed (m/s)": float((step * pair).max(1).mean() * CONTROL_HZ),
        "in-hand step (mm)": float(1000 * in_hand[both_held].mean()) if both_held.any() else float("nan"),
        "arm action": float(np.abs(act[:, :, :6])[valid].mean()),
        "finger action": float(np.abs(act[:, :, 6:])[valid].mean()),
    }
    for k, axis in enumerate("xy"):
        row[f"slope {axis}"] = float(np.polyfit(target[:, k], final[:, k], 1)[0]) if n > 1 else float("nan")
    return row


def load(path: str) -> dict:
    """The arrays :func:`demo_stats` needs from a robot-demo ``.npz``; a file without them is
    refused with the keys it lacks."""
    data = load_dataset(path, ("qpos", "observations", "actions", "rewards", "mask", "held", "target"))
    if data["qpos"].shape[-1] < OBJ_ADR + 3 or data["observations"].shape[-1] < 33:
        raise ValueError(f"{path}: qpos {data['qpos'].shape} / observations {data['observations'].shape} "
                         f"are not the relocate layout (the object at qpos[..., 30:33], palm - obj at "
                         f"observations[..., 30:33])")
    return data


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("datasets", nargs="+", help="robot-demo .npz files of experiments.translate (relocate)")
    args = p.parse_args(argv)
    rows = {path: demo_stats(load(path)) for path in args.datasets}
    print_rows("dataset", rows, ".3f")
    return rows


if __name__ == "__main__":
    main()
