"""Real human data from ../shared: DexMV's mustard example and the real hand-video track.

Skipped when ../shared is absent.
"""

import pickle
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from retarget.config import default_config
from retarget.kinematics import hand_frame
from retarget.pipeline import estimate_actions, retarget_batch, retarget_sequence
from retarget.problem import align_to_robot, build_problem
from retarget.robots import HUMAN_PALM_FRAME, gymnasium_adroit_model

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
MUSTARD = SHARED / "data" / "dexmv_relocate_mustard_example" / "hand_pose"
TRACK = SHARED / "data" / "real_hand_video" / "human_joint_right.pkl"

pytestmark = pytest.mark.shared


@pytest.fixture(scope="module")
def model():
    return gymnasium_adroit_model()


def _inside_limits(model, q):
    q = np.asarray(q)
    lo, hi = model.jnt_range[:30, 0], model.jnt_range[:30, 1]
    assert np.all(np.isfinite(q))
    assert np.all(q >= lo - 1e-5) and np.all(q <= hi + 1e-5)


@pytest.mark.skipif(not MUSTARD.exists(), reason="needs ../shared/data/dexmv_relocate_mustard_example")
def test_dexmv_mustard_example_end_to_end(model):
    n = len(list(MUSTARD.glob("joints_*.npy")))
    kp = np.stack([np.load(MUSTARD / f"joints_{i}.npy") for i in range(1, n + 1)]).astype(np.float32)
    frames = np.stack([np.load(MUSTARD / f"results_global_{i}.npy") for i in range(1, n + 1)]).astype(np.float32)
    assert kp.shape == (122, 21, 3) and frames.shape == (122, 16, 4, 4)
    # camera frame -> a world frame for the smoke test: the first frame's hand frame onto the
    # robot's reference hand frame (the real camera-to-table transform is not shipped)
    problem = build_problem(model, default_config(), use_wrist=True)
    kp_w, frames_w = align_to_robot(problem, kp, frames)
    R_h = np.asarray(hand_frame(jnp.asarray(kp_w[0, list(HUMAN_PALM_FRAME)])))
    np.testing.assert_allclose(R_h, np.asarray(problem.ref_frame), atol=1e-5)
    q, info = retarget_sequence(model, kp_w, has_wrist=True, joint_frames=frames_w)
    _inside_limits(model, q)
    assert np.all(np.isfinite(np.asarray(info.tsv_error)))
    # a real hand: the TSVs cannot be met exactly, but they are matched to a few cm at most
    assert float(np.mean(info.tsv_error)) < 0.03
    actions, qpos, qvel, qacc, ainfo = estimate_actions(model, q[None], 25.0)
    assert actions.shape == (1, 485, 30)
    for x in (actions, qpos, qvel, qacc):
        assert np.all(np.isfinite(np.asarray(x)))
    assert np.all(np.abs(np.asarray(actions)) <= 1.0)
    assert 0 <= int(ainfo.clip_count) <= actions.size


@pytest.mark.skipif(not TRACK.exists(), reason="needs ../shared/data/real_hand_video")
def test_real_video_track_hand_only(model):
    with open(TRACK, "rb") as f:
        kp = np.asarray(pickle.load(f), np.float32)
    assert kp.shape == (621, 21, 3)
    q, info = retarget_batch(model, kp[None], has_wrist=False)
    q = np.asarray(q[0])
    _inside_limits(model, q)
    np.testing.assert_allclose(q[:, :6], 0.0, atol=1e-6)  # hand-only: the arm stays fixed
    # dex-retargeting's SLSQP on its Shadow hand reaches 14.3 mm on this track
    assert float(np.mean(info.tsv_error)) < 0.02
    assert float(np.mean(info.converged)) > 0.9
    assert np.all(np.asarray(info.iterations)[0, 1:] <= default_config().solver.max_iters)
