"""DexMV's released per-frame format: the real example (skipped without ../shared) and
malformed directories written here."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from dexmv_jax import human, rotations
from dexmv_jax.human import dexmv_format, keypoints

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
EXAMPLE = SHARED / "data" / "dexmv_relocate_mustard_example"
needs_example = pytest.mark.skipif(not EXAMPLE.exists(), reason="../shared DexMV example absent")


@pytest.fixture(scope="module")
def example():
    return human.load_dexmv_dir_with_info(EXAMPLE)


def _carry_offset_std(demo, info):
    sel = (info.frame_ids >= 60) & (info.frame_ids <= 120)
    off = np.asarray(demo.keypoints[sel, 0] - demo.object_pose[sel, :3, 3])
    return off.std(axis=0)


@needs_example
def test_real_example_frames_and_alignment(example):
    demo, info = example
    assert (info.num_hand_files, info.num_object_files) == (122, 123)
    assert info.dropped_object_frames == (123,) and info.dropped_hand_frames == ()
    assert info.skipped_frames == tuple(range(1, 11))
    assert demo.num_frames == 112 and list(info.frame_ids[[0, -1]]) == [11, 122]
    assert "object frames [123]" in info.alignment
    assert info.object_name == "mustard_bottle" and demo.fps == 25.0
    for x in (demo.keypoints, demo.object_pose, demo.joint_frames):
        assert np.isfinite(np.asarray(x)).all()


@needs_example
def test_real_example_geometry(example):
    demo, info = example
    bl = np.asarray(keypoints.bone_lengths(demo.keypoints))
    assert bl.std(axis=0).max() < 1e-3
    assert float(rotations.orthonormality_error(demo.object_pose[:, :3, :3]).max()) < 1e-5
    assert 1e-3 < info.raw_rotation_error < 2e-2  # reported, then removed
    std = _carry_offset_std(demo, info)
    assert np.all(std < 0.03), std
    # Frame origins are the keypoints they belong to, and the table frame puts the bottle upright
    # on the table at the start.
    np.testing.assert_allclose(np.asarray(demo.joint_frames[:, :, :3, 3]), np.asarray(demo.keypoints[:, keypoints.FRAME_KEYPOINTS]), atol=1e-5)
    np.testing.assert_allclose(np.asarray(demo.object_pose[0, :3, 3]), [0.0, 0.0, 0.1913 / 2], atol=0.01)
    assert float(demo.object_pose[0, 2, 2]) > 0.99
    # The hand starts on the robot's side (-y) and the bottle is lifted during the carry.
    assert float(demo.keypoints[0, 0, 1]) < -0.2
    assert float(demo.object_pose[:, 2, 3].max()) > 0.15
    goal = np.asarray(human.hindsight_goal(demo))
    np.testing.assert_allclose(goal, np.asarray(demo.object_pose[-1, :3, 3]))


@needs_example
def test_without_the_camera_to_camera_transform_the_carry_drifts(example):
    demo, info = example
    cam = np.asarray(rotations.se3_inverse(jnp.asarray(info.camera_to_world)))
    raw, raw_info = human.load_dexmv_dir_with_info(
        EXAMPLE, human.DexMVLoadConfig(hand_cam_to_object_cam=None, camera_to_world=tuple(map(tuple, np.eye(4))))
    )
    assert not raw_info.camera_to_world_estimated
    # Keypoints come back in the hand camera frame, exactly the inverse of the estimated transform.
    np.testing.assert_allclose(np.asarray(raw.keypoints[0, 0]), cam[:3, :3] @ np.asarray(demo.keypoints[0, 0]) + cam[:3, 3], atol=1e-4)
    assert _carry_offset_std(raw, raw_info).max() > 0.1


def _write_dir(root, n_hand=6, n_obj=6, obj_id="14", kp_shape=(21, 3), nan_frame=None, extra=None):
    (root / "hand_pose").mkdir(parents=True)
    (root / "object_pose").mkdir()
    rng = np.random.default_rng(0)
    for i in range(1, n_hand + 1):
        kp = rng.normal(size=kp_shape).astype(np.float32) * 0.05 + [0, 0, 1.0]
        if nan_frame == i:
            kp[0, 0] = np.nan
        np.save(root / "hand_pose" / f"joints_{i}.npy", kp)
    for i in range(1, n_obj + 1):
        pose = np.concatenate([np.eye(3), [[0.0], [0.0], [1.0]]], 1)
        d = {obj_id: pose}
        if extra:
            d.update(extra)
        np.save(root / "object_pose" / f"{i}.npy", d, allow_pickle=True)
    return root


def test_malformed_directories_raise_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        human.load_dexmv_dir(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="hand_pose"):
        human.load_dexmv_dir(tmp_path / "empty")
    d = _write_dir(tmp_path / "gap")
    (d / "hand_pose" / "joints_3.npy").unlink()
    with pytest.raises(ValueError, match=r"frames \[3\] are missing"):
        human.load_dexmv_dir(d, skip_first=0)
    with pytest.raises(ValueError, match=r"expected shape \(21, 3\), got \(20, 3\)"):
        human.load_dexmv_dir(_write_dir(tmp_path / "shape", kp_shape=(20, 3)), skip_first=0)
    with pytest.raises(ValueError, match=r"non-finite values in frames \[4\]"):
        human.load_dexmv_dir(_write_dir(tmp_path / "nan", nan_frame=4), skip_first=0)
    with pytest.raises(ValueError, match="unknown YCB-Video object id '99'"):
        human.load_dexmv_dir(_write_dir(tmp_path / "id", obj_id="99"), skip_first=0)
    with pytest.raises(ValueError, match="6 hand frames but 9 object frames"):
        human.load_dexmv_dir(_write_dir(tmp_path / "count", n_obj=9), skip_first=0)
    with pytest.raises(ValueError, match="2 objects present"):
        human.load_dexmv_dir(_write_dir(tmp_path / "two", extra={"5": np.eye(4)[:3]}), skip_first=0)
    with pytest.raises(TypeError, match="unknown DexMV load options"):
        human.load_dexmv_dir(_write_dir(tmp_path / "opt"), skip=0)


def test_a_written_sequence_round_trips_through_the_loader(tmp_path):
    """Writes a known scene in DexMV's layout (two cameras) and checks the loader undoes it."""
    T = 8
    kp_w, frames_w = human.hand_model.forward_kinematics(
        rotations.se3(jnp.asarray(np.eye(3), jnp.float32), jnp.array([0.05, -0.25, 0.12])), jnp.zeros(20)
    )
    kp_w = np.asarray(kp_w)
    frames_w = np.asarray(frames_w)
    obj_w = np.asarray(rotations.se3(rotations.rot_z(0.3), jnp.array([0.0, 0.0, 0.0813 / 2])))
    world_to_hand = np.asarray(rotations.se3(rotations.so3_exp(jnp.array([2.2, 0.1, -0.4])), jnp.array([0.05, 0.1, 1.1])))
    hand_to_obj_cam = np.asarray(rotations.se3(rotations.so3_exp(jnp.array([0.3, -1.0, 0.2])), jnp.array([0.5, 0.4, 0.3])))
    root = tmp_path / "seq"
    (root / "hand_pose").mkdir(parents=True)
    (root / "object_pose").mkdir()
    for i in range(1, T + 1):
        np.save(root / "hand_pose" / f"joints_{i}.npy", (kp_w @ world_to_hand[:3, :3].T + world_to_hand[:3, 3]).astype(np.float32))
        np.save(root / "hand_pose" / f"results_global_{i}.npy", (world_to_hand @ frames_w).astype(np.float32))
    for i in range(1, T + 2):  # one more object frame, as in DexMV's example
        obj_cam = hand_to_obj_cam @ world_to_hand @ obj_w
        np.save(root / "object_pose" / f"{i}.npy", {"14": obj_cam[:3]}, allow_pickle=True)
    cfg = human.DexMVLoadConfig(
        skip_first=2,
        hand_cam_to_object_cam=tuple(map(tuple, hand_to_obj_cam)),
        camera_to_world=tuple(map(tuple, np.asarray(rotations.se3_inverse(jnp.asarray(world_to_hand))))),
    )
    demo, info = human.load_dexmv_dir_with_info(root, cfg)
    assert demo.num_frames == T - 2 and info.dropped_object_frames == (T + 1,)
    np.testing.assert_allclose(np.asarray(demo.keypoints[0]), kp_w, atol=1e-5)
    np.testing.assert_allclose(np.asarray(demo.object_pose[-1]), obj_w, atol=1e-5)
    np.testing.assert_allclose(np.asarray(demo.joint_frames[0]), frames_w, atol=1e-5)
    # With the table frame estimated instead, the mug stands upright at the origin.
    est = human.load_dexmv_dir(root, cfg, camera_to_world=None)
    np.testing.assert_allclose(np.asarray(est.object_pose[0, :3, 3]), [0, 0, 0.0813 / 2], atol=1e-5)
    np.testing.assert_allclose(np.asarray(est.object_pose[0, :3, 2]), [0, 0, 1], atol=1e-5)
