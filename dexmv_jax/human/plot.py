"""A picture of a human demo: hand keypoints at a few frames and the wrist/object paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexmv_jax.human import data, keypoints

_FINGER_COLORS = ("tab:red", "tab:orange", "tab:green", "tab:blue", "tab:purple")


def plot_demo(
    demo: data.HumanDemo,
    path: str | Path | None = None,
    *,
    num_frames: int = 5,
    title: str | None = None,
):
    """Plots one demo (a batch is plotted by its first demo) and optionally saves it as PNG.

    Three panels: a 3-D view with hand skeletons at ``num_frames`` evenly spaced valid frames
    and the wrist and object trajectories; a top view (x-y) of the same; and the object's
    height and the wrist-to-object distance over time.

    Returns:
      The matplotlib figure.
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if demo.batch_shape:
        demo = data.index(demo, (0,) * len(demo.batch_shape)) if len(demo.batch_shape) > 1 else data.index(demo, 0)
    kp = np.asarray(demo.keypoints, float)
    mask = np.asarray(demo.mask) > 0
    valid = np.flatnonzero(mask & np.isfinite(kp).all(axis=(1, 2)))
    if valid.size == 0:
        raise ValueError("plot_demo: the demo has no valid frame")
    t = np.arange(demo.num_frames) / demo.fps
    shown = valid[np.linspace(0, valid.size - 1, min(num_frames, valid.size)).round().astype(int)]
    obj = None
    if demo.object_pose is not None:
        ok = mask & (np.asarray(demo.object_mask) > 0)
        obj = np.where(ok[:, None], np.asarray(demo.object_pose)[:, :3, 3], np.nan)
    wrist = np.where(mask[:, None], kp[:, 0], np.nan)

    fig = plt.figure(figsize=(15, 5))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax_top = fig.add_subplot(1, 3, 2)
    ax_t = fig.add_subplot(1, 3, 3)
    shades = np.linspace(0.35, 1.0, len(shown))
    for alpha, i in zip(shades, shown):
        for f, chain in enumerate(keypoints.FINGER_KEYPOINTS):
            pts = kp[i, (0,) + chain]
            ax3.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=_FINGER_COLORS[f], alpha=alpha, lw=1.2)
            ax_top.plot(pts[:, 0], pts[:, 1], color=_FINGER_COLORS[f], alpha=alpha, lw=1.0)
    ax3.plot(wrist[:, 0], wrist[:, 1], wrist[:, 2], "k--", lw=1, label="wrist")
    ax_top.plot(wrist[:, 0], wrist[:, 1], "k--", lw=1, label="wrist")
    if obj is not None:
        ax3.plot(obj[:, 0], obj[:, 1], obj[:, 2], color="tab:brown", lw=2, label=demo.object_name)
        ax3.scatter(*obj[shown].T, color="tab:brown", s=20)
        ax_top.plot(obj[:, 0], obj[:, 1], color="tab:brown", lw=2, label=demo.object_name)
        ax_top.scatter(obj[shown, 0], obj[shown, 1], color="tab:brown", s=20)
        ax_t.plot(t, obj[:, 2], color="tab:brown", label="object z [m]")
        ax_t.plot(t, np.linalg.norm(wrist - obj, axis=1), color="k", label="|wrist - object| [m]")
    ax_t.plot(t, wrist[:, 2], "k--", label="wrist z [m]")
    for i in shown:
        ax_t.axvline(t[i], color="0.85", lw=0.8)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.legend(loc="upper left", fontsize=8)
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_top.set_xlabel("x [m]")
    ax_top.set_ylabel("y [m]")
    ax_top.set_title("top view")
    ax_t.set_xlabel("time [s]")
    ax_t.legend(fontsize=8)
    ax_t.set_title("over time")
    head = title or (
        f"{demo.task} / {demo.object_name or 'hand only'} ({demo.source}), "
        f"{valid.size} frames at {demo.fps:g} Hz"
    )
    fig.suptitle(head)
    fig.tight_layout()
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
        plt.close(fig)
    return fig
