"""Human demonstrations: data model, loaders (DexMV files, keypoint tracks, video), cleaning,
a MANO-free hand model, a synthetic demo generator with pose-estimation noise, and plots.

Typical use::

    from dexmv_jax import human
    demo = human.load_dexmv_dir("../shared/data/dexmv_relocate_mustard_example")
    demo = human.smooth(human.fill_missing(demo))
    batch = human.generate("relocate", "mug", 100, jax.random.PRNGKey(0), noise="2cam_post")
    human.save("demos.npz", batch)
"""

from dexmv_jax.human import hand_model
from dexmv_jax.human.clean import (
    SmoothConfig,
    default_smooth_config,
    dexmv_nominal_smooth_config,
    estimate_table_frame,
    fill_missing,
    gap_runs,
    longest_gap,
    nearest_valid_index,
    smooth,
    strip_missing_object,
    transform,
)
from dexmv_jax.human.data import (
    HumanDemo,
    hindsight_goal,
    index,
    make_demo,
    pad,
    slice_frames,
    stack,
    trim_padding,
    unstack,
    validate,
    valid_length,
)
from dexmv_jax.human.dexmv_format import (
    DexMVLoadConfig,
    DexMVLoadInfo,
    load_dexmv_dir,
    load_dexmv_dir_with_info,
)
from dexmv_jax.human.io import load, load_many, save, save_many
from dexmv_jax.human.keypoints import (
    bone_lengths,
    chirality,
    load_keypoint_track,
    mirror_hand,
    to_hand_local,
    wrist_frame,
)
from dexmv_jax.human.noise import NoiseConfig, add_noise, mpjpe
from dexmv_jax.human.plot import plot_demo
from dexmv_jax.human.synthetic import SynthConfig, SyntheticInfo, generate, generate_with_info
from dexmv_jax.human.video import load_video

__all__ = [
    "DexMVLoadConfig",
    "DexMVLoadInfo",
    "HumanDemo",
    "NoiseConfig",
    "SmoothConfig",
    "SynthConfig",
    "SyntheticInfo",
    "add_noise",
    "bone_lengths",
    "chirality",
    "default_smooth_config",
    "dexmv_nominal_smooth_config",
    "estimate_table_frame",
    "fill_missing",
    "gap_runs",
    "generate",
    "generate_with_info",
    "hand_model",
    "hindsight_goal",
    "index",
    "load",
    "load_dexmv_dir",
    "load_dexmv_dir_with_info",
    "load_keypoint_track",
    "load_many",
    "load_video",
    "longest_gap",
    "make_demo",
    "mirror_hand",
    "mpjpe",
    "nearest_valid_index",
    "pad",
    "plot_demo",
    "save",
    "save_many",
    "slice_frames",
    "smooth",
    "stack",
    "strip_missing_object",
    "to_hand_local",
    "transform",
    "trim_padding",
    "unstack",
    "valid_length",
    "validate",
    "wrist_frame",
]
