"""Video -> keypoints with MediaPipe (optional extra [video]); skipped without it or the video."""

import pickle
from pathlib import Path

import numpy as np
import pytest

from dexmv_jax import human
from dexmv_jax.human import keypoints, video

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VIDEO = SHARED / "data" / "real_hand_video" / "human_hand_video.mp4"
TRACK = SHARED / "data" / "real_hand_video" / "human_joint_right.pkl"
FRAMES = 150

pytestmark = [
    pytest.mark.skipif(not video.available(), reason="optional extra [video] (mediapipe, opencv) not installed"),
    pytest.mark.skipif(not VIDEO.exists(), reason="../shared real hand video absent"),
]


def _pairwise(kp):
    return np.linalg.norm(kp[:, :, None] - kp[:, None, :], axis=-1)


def test_video_gives_the_same_track_as_the_shipped_keypoints():
    demo = human.load_video(VIDEO, side="right", max_frames=FRAMES)
    assert demo.source == "video" and demo.hand_only and abs(demo.fps - 30.0) < 0.5
    assert demo.num_frames == FRAMES
    mask = np.asarray(demo.mask) > 0
    assert mask.mean() > 0.95  # the hand is visible throughout
    kp = np.asarray(demo.keypoints)[mask]
    assert float(keypoints.chirality(kp).min()) > 0  # tracked as a right hand
    np.testing.assert_allclose(kp[:, 0], 0.0, atol=1e-6)
    ref = np.stack(pickle.load(open(TRACK, "rb")))[:FRAMES][mask]
    # Both are MediaPipe world landmarks in some wrist frame: compare rotation-free geometry.
    diff = np.abs(_pairwise(kp) - _pairwise(ref)).mean()
    assert diff < 0.01, diff
