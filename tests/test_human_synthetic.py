"""Synthetic human demos: hand model, grasp contacts, object motion, noise MPJPE, speed."""

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dexmv_jax import human, rotations
from dexmv_jax.human import hand_model, keypoints, noise, objects, synthetic

N = 100
# Objects whose primitive grasp reliably puts two or more fingertips on the surface.
WELL_GRASPED = ("mustard_bottle", "sugar_box", "tomato_soup_can", "mug")


@pytest.fixture(scope="module")
def relocate():
    """100 clean demos per relocate object; one compiled program serves all five."""
    out = {}
    for i, obj in enumerate(objects.RELOCATE_OBJECTS):
        out[obj] = synthetic.generate_with_info("relocate", obj, N, jax.random.PRNGKey(i), noise=None)
    return out


@pytest.fixture(scope="module")
def others():
    return {
        "pour": synthetic.generate_with_info("pour", "mug", N, jax.random.PRNGKey(10), noise=None),
        "place_inside": synthetic.generate_with_info("place_inside", "banana", N, jax.random.PRNGKey(11), noise=None),
        "relocate (side grasp)": synthetic.generate_with_info(
            "relocate", "mustard_bottle", N, jax.random.PRNGKey(12), noise=None,
            cfg=dataclasses.replace(synthetic.default_config(), grasp="side")),
    }


def _all(relocate, others):
    yield from (("relocate", o, d, i) for o, (d, i) in relocate.items())
    yield from ((t, d.object_name, d, i) for t, (d, i) in others.items())


def test_hand_model_respects_bone_lengths_and_limits():
    shape = hand_model.sample_shape(jax.random.PRNGKey(0))
    A = hand_model.clip_angles(jnp.asarray(np.random.default_rng(0).uniform(-2, 2, (50, 20)), jnp.float32))
    assert np.all(np.asarray(A) >= hand_model.JOINT_LIMITS[:, 0] - 1e-7)
    assert np.all(np.asarray(A) <= hand_model.JOINT_LIMITS[:, 1] + 1e-7)
    kp, frames = hand_model.forward_kinematics(jnp.eye(4), A, shape)
    np.testing.assert_allclose(np.asarray(keypoints.bone_lengths(kp)), np.broadcast_to(np.asarray(shape.bone_lengths), (50, 20)), atol=1e-6)
    # MANO convention: R_k^T (child - joint_k) is the same rest offset in every pose.
    rest = np.asarray(hand_model.rest_offsets(shape))
    for k, j in enumerate(keypoints.FRAME_KEYPOINTS[1:], start=1):
        child = j + 1
        local = np.einsum("tji,tj->ti", np.asarray(frames[:, k, :3, :3]), np.asarray(kp[:, child] - kp[:, j]))
        np.testing.assert_allclose(local, np.broadcast_to(rest[child], local.shape), atol=1e-6)
    assert float(shape.scale) != 1.0


def test_clean_keypoints_keep_each_subjects_bone_lengths(relocate, others):
    for task, obj, demo, info in _all(relocate, others):
        bl = np.asarray(keypoints.bone_lengths(info.clean_keypoints))
        np.testing.assert_allclose(bl, np.broadcast_to(np.asarray(info.bone_lengths)[:, None], bl.shape), atol=2e-6, err_msg=f"{task}/{obj}")
        scales = np.asarray(info.bone_lengths).mean(1) / keypoints.BONE_LENGTHS_M.mean()
        assert scales.std() > 0.02, "subjects should differ in size"


def test_object_rests_until_the_grasp_closes_then_moves_rigidly(relocate, others):
    for task, obj, demo, info in _all(relocate, others):
        pose = np.asarray(info.clean_object_pose)
        wrist = np.asarray(demo.joint_frames[:, :, 0])
        c = np.asarray(info.contact_frame)
        rel_end = np.asarray(info.release_frame)
        for b in range(N):
            np.testing.assert_array_equal(pose[b, : c[b] + 1], np.broadcast_to(pose[b, 0], pose[b, : c[b] + 1].shape))
            held = slice(c[b], min(rel_end[b], int(info.length[b])))
            rel = np.einsum("tji,tjk->tik", wrist[b, held, :3, :3], pose[b, held, :3, :3])
            np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=2e-4, err_msg=f"{task}/{obj}")
        # And it does move afterwards.
        L = np.asarray(info.length)
        moved = np.linalg.norm(pose[np.arange(N), L - 1, :3, 3] - pose[:, 0, :3, 3], axis=-1)
        assert moved.min() > 0.05, (task, obj)


def test_relocate_ends_at_its_goal_with_goals_in_dexmvs_ranges(relocate):
    for obj, (demo, info) in relocate.items():
        L = np.asarray(info.length)
        end = np.asarray(demo.object_pose)[np.arange(N), L - 1, :3, 3]
        goal = np.asarray(info.goal)
        np.testing.assert_allclose(end, goal, atol=1e-4)
        np.testing.assert_allclose(np.asarray(human.hindsight_goal(demo)), goal, atol=1e-4)
        assert goal[:, 0].min() >= -0.30 and goal[:, 0].max() <= 0.10
        assert np.abs(goal[:, 1]).max() <= 0.15 and goal[:, 2].min() >= 0.15 and goal[:, 2].max() <= 0.25
        start = np.asarray(demo.object_pose[:, 0, :3, 3])
        np.testing.assert_allclose(start[:, 2], objects.YCB_SIZE[obj][2] * 0.8 / 2, atol=1e-6)
        assert np.abs(start[:, 0] + 0.06).max() <= 0.011 and np.abs(start[:, 1]).max() <= 0.04
        # the hand starts at rest, above the object (the robot's longer fingers hang below it)
        wrist0 = np.asarray(demo.keypoints[:, 0, 0])
        top = objects.YCB_SIZE[obj][2] * 0.8
        z0 = max(0.15, top + synthetic.START_CLEARANCE)
        assert np.abs(wrist0 - [0.0, -0.2, z0]).max() <= 0.031, obj
        assert (np.asarray(demo.keypoints[:, 0, :, 2]).min(axis=-1) > top).all(), obj


def _hand_clearance(demo, info, b, t):
    """Per keypoint: distance to the object primitive minus its contact radius, and height."""
    params = synthetic.object_params(demo.object_name, demo.object_scale, np.asarray(demo.object_pose[b, 0, :3, :3]))
    kp = jnp.asarray(info.clean_keypoints[b, t])
    d = np.asarray(synthetic.world_sdf(params, info.clean_object_pose[b, t], kp))
    s = float(np.mean(np.asarray(info.bone_lengths[b]) / keypoints.BONE_LENGTHS_M))
    cfg = synthetic.default_config()
    r = np.full(21, cfg.joint_radius * s)
    r[list(keypoints.FINGERTIPS)] = cfg.tip_radius * s
    r[[0, 1, 5, 9, 13, 17]] = 0.0  # palm-side joints: checked against the palm gap below
    return d - r, np.asarray(kp[:, 2])


def test_grasps_touch_the_surface_without_entering_it(relocate, others):
    for task, obj, demo, info in _all(relocate, others):
        clear = np.asarray(info.finger_clearance)
        worst = []
        for b in range(0, N, 10):
            c = int(info.contact_frame[b])
            d, z = _hand_clearance(demo, info, b, c)
            worst.append(d.min())
            assert z.min() > -1e-3, f"{task}/{obj}: hand below the table"
        assert min(worst) > -1e-3, f"{task}/{obj}: a finger is inside the object ({min(worst):.4f} m)"
        assert clear.min() > -1e-3
        near = (clear < 0.01).sum(axis=1)
        # Flat objects (clamp, banana) are only held to "never inside".
        if obj in WELL_GRASPED:
            assert np.mean(near >= 2) >= 0.95, (task, obj, np.mean(near >= 2))


def test_top_grasps_keep_the_thumb_side_level_side_grasps_tilt_it_down(relocate, others):
    def radial_z(demo, info):  # z of the wrist frame's radial (thumb-side) axis at the grasp
        frames = np.asarray(demo.joint_frames[:, :, 0])
        return frames[np.arange(N), np.asarray(info.contact_frame), 2, 2]

    top = radial_z(*relocate["mustard_bottle"])
    side = radial_z(*others["relocate (side grasp)"])
    assert np.abs(top).max() < 0.2, np.abs(top).max()  # about level: rot_y of +-0.15 rad
    assert side.max() < -0.2, side.max()  # the handshake's tilt of R_SIDE_TILT_DEG


def test_grasp_choice_is_checked():
    with pytest.raises(ValueError, match="valid"):
        synthetic.SynthConfig(grasp="palm")
    with pytest.raises(ValueError, match="tall objects"):
        synthetic.object_params("mug", 1.0, grasp="side")


def test_pour_tilts_the_mug_over_the_tank_and_place_puts_the_banana_in_the_mug(others):
    demo, info = others["pour"]
    L = np.asarray(info.length)
    end = np.asarray(demo.object_pose)[np.arange(N), L - 1]
    np.testing.assert_allclose(end[:, :3, 3], np.asarray(info.goal), atol=0.08)
    tilt = np.degrees(np.arccos(np.clip(end[:, 2, 2], -1, 1)))
    assert tilt.min() > 60.0
    tank = np.asarray(synthetic.POUR_TANK_POS)
    assert np.abs(end[:, :2, 3] - tank[:2]).max() < 0.15
    demo, info = others["place_inside"]
    L = np.asarray(info.length)
    end = np.asarray(demo.object_pose)[np.arange(N), L - 1]
    mug_r = 0.045 * synthetic.default_config().place_mug_scale
    assert np.linalg.norm(end[:, :2, 3], axis=1).max() < mug_r
    long_axis = end[:, :3, 1]  # the banana's long axis (its y) ends up vertical
    assert np.degrees(np.arccos(np.abs(long_axis[:, 2]))).max() < 30.0
    rel = np.asarray(info.release_frame)
    for b in range(0, N, 10):
        seg = np.asarray(demo.object_pose[b, rel[b] : L[b]])
        np.testing.assert_allclose(seg, np.broadcast_to(seg[0], seg.shape), atol=1e-6)


def test_generation_is_deterministic_and_fast(relocate):
    key = jax.random.PRNGKey(0)
    a = synthetic.generate("relocate", "mustard_bottle", N, key, noise="2cam")
    t0 = time.perf_counter()
    b = synthetic.generate("relocate", "mustard_bottle", N, key, noise="2cam")
    jax.block_until_ready(b.keypoints)
    elapsed = time.perf_counter() - t0
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    c = synthetic.generate("relocate", "mustard_bottle", N, jax.random.PRNGKey(1), noise="2cam")
    assert not np.allclose(np.asarray(c.object_pose[:, -1]), np.asarray(a.object_pose[:, -1]))
    assert elapsed < 5.0, f"100 demos took {elapsed:.2f} s once compiled"


@pytest.mark.parametrize("preset", ["1cam", "1cam_post", "2cam", "2cam_post"])
def test_noise_presets_reproduce_the_papers_mpjpe(relocate, preset):
    demo, info = relocate["mug"]
    cfg = noise.PRESETS[preset]
    noisy = noise.add_noise(demo, jax.random.PRNGKey(3), preset)
    err = float(noise.mpjpe(noisy.keypoints, info.clean_keypoints, noisy.mask)) * 1000
    assert abs(err - cfg.mpjpe_mm) <= 0.1 * cfg.mpjpe_mm, (preset, err)
    # Temporally correlated: consecutive errors are alike.
    e = np.asarray(noisy.keypoints - info.clean_keypoints)[..., 0]
    ok = np.asarray(noisy.mask[:, 1:] * noisy.mask[:, :-1]) > 0
    corr = np.corrcoef(e[:, 1:][ok].ravel(), e[:, :-1][ok].ravel())[0, 1]
    assert corr > 0.5
    dropped = np.asarray((demo.mask > 0) & (noisy.mask == 0))
    if cfg.dropout_rate > 0:
        assert dropped.any() and np.isnan(np.asarray(noisy.keypoints)[dropped]).all()
        filled = human.fill_missing(noisy, max_gap=cfg.dropout_max_frames * 3)
        assert np.isfinite(np.asarray(filled.keypoints)[np.asarray(filled.mask) > 0]).all()
    else:
        assert not dropped.any()


def test_unknown_task_and_object_raise():
    with pytest.raises(ValueError, match="valid tasks"):
        synthetic.generate("stack", "mug", 2, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="has no object 'banana'"):
        synthetic.generate("relocate", "banana", 2, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="unknown noise setting"):
        noise.get_noise("3cam")
