"""HumanDemo data model, compact format, cleaning kernels, keypoint tracks and the plot CLI."""

import functools
import pickle
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dexmv_jax import human, rotations
from dexmv_jax.human import clean, data, keypoints
from experiments import plot_demo as plot_cli

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
TRACK = SHARED / "data" / "real_hand_video" / "human_joint_right.pkl"
RNG = np.random.default_rng(2)


@functools.lru_cache(maxsize=None)
def _hand(T=30):
    """A plausible moving right hand: the reference hand model with drifting wrist and angles."""
    t = np.linspace(0, 1, T)
    W = rotations.se3(rotations.rot_z(jnp.asarray(0.3 * t, jnp.float32)), jnp.asarray(np.stack([0.1 * t, -0.2 + 0 * t, 0.15 + 0.05 * t], 1), jnp.float32))
    A = jnp.asarray(0.4 * np.sin(np.pi * t)[:, None] * np.ones(20), jnp.float32)
    kp, frames = human.hand_model.forward_kinematics(W, A)
    kp, frames = np.asarray(kp), np.asarray(frames)
    kp.setflags(write=False)
    frames.setflags(write=False)
    return kp, frames


def _demo(T=30, with_object=True):
    kp, frames = _hand(T)
    obj = None
    if with_object:
        obj = np.tile(np.eye(4, dtype=np.float32), (T, 1, 1))
        obj[:, :3, 3] = [0.0, 0.0, 0.04]
        obj[T // 2 :, 2, 3] += np.linspace(0, 0.1, T - T // 2)
    return human.make_demo(kp, fps=25.0, task="relocate", object_pose=obj, joint_frames=frames,
                           object_name="mug" if with_object else None)


def test_make_demo_validates_shapes_and_names():
    kp, _ = _hand(10)
    with pytest.raises(ValueError, match=r"keypoints must be \[\.\.\., T, 21, 3\]"):
        human.make_demo(kp[:, :20], fps=25.0, task="relocate")
    with pytest.raises(ValueError, match="unknown object"):
        human.make_demo(kp, fps=25.0, task="relocate", object_pose=np.tile(np.eye(4), (10, 1, 1)), object_name="cup")
    with pytest.raises(ValueError, match="unknown task"):
        human.make_demo(kp, fps=25.0, task="stack")
    with pytest.raises(ValueError, match="object_pose must be"):
        human.make_demo(kp, fps=25.0, task="relocate", object_pose=np.tile(np.eye(4), (9, 1, 1)), object_name="mug")


def test_stack_pads_with_masks_and_unstack_trims():
    a, b = _demo(30), _demo(20)
    batch = human.stack([a, b])
    assert batch.batch_shape == (2,) and batch.num_frames == 30
    np.testing.assert_array_equal(np.asarray(batch.lengths), [30, 20])
    assert float(batch.mask[1, 20:].sum()) == 0.0
    out = human.unstack(batch)
    np.testing.assert_array_equal(np.asarray(out[1].keypoints), np.asarray(b.keypoints))
    with pytest.raises(ValueError, match="static fields"):
        human.stack([a, a.replace(fps=30.0)])


def test_save_load_round_trips_exactly(tmp_path):
    one = _demo(30)
    hand_only = _demo(12, with_object=False)
    batch = human.stack([_demo(30), _demo(25)])
    for d, name in [(one, "one"), (hand_only, "hand"), (batch, "batch")]:
        back = human.load(human.save(tmp_path / name, d))
        assert jax.tree.structure(back) == jax.tree.structure(d)
        for x, y in zip(jax.tree.leaves(back), jax.tree.leaves(d)):
            assert x.dtype == y.dtype
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert data.static_fields(back) == data.static_fields(d)
    many = human.load_many(human.save_many(tmp_path / "many.npz", [one, hand_only]))
    assert [m.num_frames for m in many] == [30, 12] and many[1].hand_only


def test_load_rejects_foreign_and_future_files(tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="no __meta__"):
        human.load(tmp_path / "x.npz")
    import json

    np.savez(tmp_path / "y.npz", __meta__=np.array(json.dumps({"format": "dexmv-jax/human-demo", "version": 99})))
    with pytest.raises(ValueError, match="version 99"):
        human.load(tmp_path / "y.npz")
    with pytest.raises(FileNotFoundError):
        human.load(tmp_path / "none.npz")


def test_fill_missing_uses_nearest_valid_frame_and_enforces_the_limit():
    d = _demo(30)
    kp = np.asarray(d.keypoints).copy()
    kp[5:8] = np.nan  # three missing frames: 5, 6 <- 4 ; 7 <- 8
    mask = np.ones(30, np.float32)
    mask[12] = 0.0
    mask[27:] = 0.0  # trailing: the sequence ends at 26
    d2 = d.replace(keypoints=jnp.asarray(kp), mask=jnp.asarray(mask))
    f = human.fill_missing(d2, max_gap=3)
    fk = np.asarray(f.keypoints)
    np.testing.assert_array_equal(fk[5], kp[4])
    np.testing.assert_array_equal(fk[6], kp[4])
    np.testing.assert_array_equal(fk[7], kp[8])
    np.testing.assert_array_equal(fk[12], kp[11])
    np.testing.assert_array_equal(np.asarray(f.mask), (np.arange(30) < 27).astype(np.float32))
    assert np.isfinite(fk[:27]).all()
    with pytest.raises(ValueError, match=r"frames 5-7 \(3 in a row\)"):
        human.fill_missing(d2, max_gap=2)
    # The same on a batch, naming the demo.
    with pytest.raises(ValueError, match="demo 1: frames 5-7"):
        human.fill_missing(human.stack([d, d2]), max_gap=2)
    np.testing.assert_array_equal(np.asarray(human.longest_gap(jnp.asarray(np.isfinite(kp).all((1, 2)) & (mask > 0))))[()], 3)


def test_smooth_batch_equals_each_demo_and_keeps_frames_consistent():
    a, b = _demo(30), _demo(22)
    noisy = [d.replace(keypoints=d.keypoints + 0.005 * RNG.normal(size=d.keypoints.shape).astype(np.float32)) for d in (a, b)]
    sb = human.smooth(human.stack(noisy))
    for i, d in enumerate(noisy):
        s = human.smooth(d)
        L = d.num_frames
        np.testing.assert_allclose(np.asarray(sb.keypoints[i, :L]), np.asarray(s.keypoints), atol=1e-5)
    # Frame origins stay on their keypoints; rotations stay rotations.
    np.testing.assert_allclose(np.asarray(sb.joint_frames[..., :3, 3]), np.asarray(sb.keypoints[:, :, keypoints.FRAME_KEYPOINTS]), atol=1e-6)
    assert float(rotations.orthonormality_error(sb.object_pose[..., :3, :3]).max()) < 1e-5
    # Smoothing removes most of the added noise.
    err_raw = np.abs(np.asarray(noisy[0].keypoints) - np.asarray(a.keypoints)).mean()
    err_s = np.abs(np.asarray(human.smooth(noisy[0]).keypoints) - np.asarray(a.keypoints)).mean()
    assert err_s < 0.6 * err_raw


def test_transform_strip_and_hindsight_goal():
    d = _demo(30)
    T = np.asarray(rotations.se3(rotations.rot_z(0.7), jnp.array([0.1, 0.2, 0.3])))
    moved = human.transform(d, T)
    np.testing.assert_allclose(np.asarray(moved.camera_to_world), T, atol=1e-6)
    np.testing.assert_allclose(np.asarray(moved.keypoints[3, 7]), T[:3, :3] @ np.asarray(d.keypoints[3, 7]) + T[:3, 3], atol=1e-6)
    om = np.ones(30, np.float32)
    om[:4] = 0.0
    om[26:] = 0.0
    s = human.strip_missing_object(d.replace(object_mask=jnp.asarray(om)))
    assert float(s.mask.sum()) == 22.0
    np.testing.assert_array_equal(np.asarray(s.keypoints[0]), np.asarray(d.keypoints[4]))
    np.testing.assert_allclose(np.asarray(human.hindsight_goal(s)), np.asarray(d.object_pose[25, :3, 3]))
    with pytest.raises(ValueError, match="hand-only"):
        human.hindsight_goal(_demo(5, with_object=False))


def test_estimate_table_frame_recovers_a_known_camera():
    # An upright mug at (0.02, -0.01, h/2) and a wrist in front of it (-y), seen from a camera.
    h = 0.0813
    R_obj = np.asarray(rotations.rot_z(0.4))
    obj_w = np.asarray(rotations.se3(R_obj, jnp.array([0.02, -0.01, h / 2])))
    wrist_w = np.array([0.02, -0.3, 0.1])
    C = np.asarray(rotations.se3(rotations.so3_exp(jnp.array([2.0, -0.5, 0.3])), jnp.array([0.1, 0.2, 1.0])))  # world -> camera
    obj_c = np.tile(C @ obj_w, (3, 1, 1))
    wrist_c = np.tile(C[:3, :3] @ wrist_w + C[:3, 3], (3, 1))
    T = np.asarray(human.estimate_table_frame(jnp.asarray(obj_c), jnp.asarray(wrist_c), "mug", origin_xy=(0.02, -0.01)))
    np.testing.assert_allclose(T @ C, np.eye(4), atol=1e-5)
    T2 = np.asarray(human.estimate_table_frame(jnp.asarray(obj_c), jnp.asarray(wrist_c), "mug", yaw="object"))
    up = (T2 @ obj_c[0])[:3, 2]
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-5)


def test_keypoint_track_masks_lost_frames_and_mirrors_left_hands(tmp_path):
    kp, _ = _hand(20)
    frames = [kp[i] for i in range(20)]
    frames[3] = None
    bad = kp[7].copy()
    bad[2, 1] = np.nan
    frames[7] = bad
    path = tmp_path / "track.pkl"
    path.write_bytes(pickle.dumps(frames))
    d = human.load_keypoint_track(path, fps=30.0)
    assert d.hand_only and d.task == "hand_only" and d.fps == 30.0
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(d.mask) == 0), [3, 7])
    with pytest.raises(ValueError, match=r"frames have no detection or non-finite values: \[3, 7\]"):
        human.load_keypoint_track(path, on_nan="error")
    filled = human.fill_missing(d)
    assert np.isfinite(np.asarray(filled.keypoints)).all()
    left = np.asarray(keypoints.mirror_hand(jnp.asarray(kp)))
    dl = human.load_keypoint_track(left, side="left")
    assert dl.mirrored
    np.testing.assert_allclose(np.asarray(dl.keypoints), kp, atol=1e-5)  # mirroring twice is the identity
    bent = jnp.asarray(kp[1:-1])  # the first and last frames are a flat hand
    assert float(keypoints.chirality(bent).min()) > 0 > float(keypoints.chirality(keypoints.mirror_hand(bent)).max())
    np.testing.assert_allclose(np.asarray(keypoints.bone_lengths(jnp.asarray(left))), np.asarray(keypoints.bone_lengths(jnp.asarray(kp))), atol=1e-6)
    with pytest.raises(ValueError, match=r"frame 0 has shape \(20, 3\)"):
        human.load_keypoint_track([kp[0, :20]])


def test_hand_local_frame_matches_the_hand_model_wrist():
    kp, frames = _hand(10)
    R_est = np.asarray(keypoints.wrist_frame(jnp.asarray(kp)))
    cos = (np.trace(np.einsum("tji,tjk->tik", R_est, frames[:, 0, :3, :3]), axis1=1, axis2=2) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 12.0
    local = np.asarray(keypoints.to_hand_local(jnp.asarray(kp)))
    np.testing.assert_allclose(local[:, 0], 0.0, atol=1e-7)
    assert np.all(local[:, 9, 0] < -0.05)  # the middle MCP is distal, along -x


@pytest.mark.skipif(not TRACK.exists(), reason="../shared/data/real_hand_video absent")
def test_real_keypoint_track_loads_as_a_hand_only_demo():
    d = human.load_keypoint_track(TRACK, fps=30.0)
    assert d.keypoints.shape == (621, 21, 3) and float(d.mask.sum()) == 621
    assert np.isfinite(np.asarray(d.keypoints)).all()
    np.testing.assert_allclose(np.asarray(d.keypoints[:, 0]), 0.0, atol=1e-9)  # wrist-centred
    assert float(keypoints.chirality(d.keypoints).min()) > 0  # a right hand


def test_plot_cli_writes_a_png(tmp_path):
    f = human.save(tmp_path / "demo.npz", human.stack([_demo(30), _demo(20)]))
    out = tmp_path / "demo.png"
    assert plot_cli.main([str(f), "--out", str(out), "--index", "1"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    with pytest.raises(SystemExit, match="no such file"):
        plot_cli.main([str(tmp_path / "missing.npz"), "--out", str(out)])
    with pytest.raises(SystemExit, match="synthetic:<task>:<object>"):
        plot_cli.main(["synthetic:relocate", "--out", str(out)])
