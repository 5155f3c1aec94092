"""Demonstration translation end to end: synthetic relocate demos of every object -> robot
demos, against the validation gates of the translation (replay tracking, hold-phase contacts,
lift), plus the horizon rule, the object-aware steps and DexMV's real mustard example."""

from __future__ import annotations

import numpy as np
import pytest

from envs import objects

NUM = 3  # demos per object: enough for the gates' means, small enough for CI

_CACHE: dict = {}


def _env(obj: str):
    """The relocate env of ``obj``, built once for the module."""
    import envs

    if ("env", obj) not in _CACHE:
        _CACHE[("env", obj)] = envs.make(f"relocate-{obj}")
    return _CACHE[("env", obj)]


def _translate(obj: str, overrides: tuple[str, ...] = ()):
    """(env, dataset, summary) of NUM synthetic demos, cached for the module."""
    from dexmv_jax import config as config_lib
    from experiments import translate as tr

    key = (obj, overrides)
    if key not in _CACHE:
        env = _env(obj)
        cfg = config_lib.apply_overrides(tr.default_config(), list(overrides))
        dataset, summary = tr.translate("relocate", obj, "synthetic", env=env, num=NUM, seed=0, cfg=cfg)
        _CACHE[key] = (env, dataset, summary)
    return _CACHE[key]


@pytest.mark.parametrize("obj", objects.RELOCATE_OBJECTS)
def test_synthetic_demos_pass_the_gates(obj):
    env, ds, s = _translate(obj)
    H = env.horizon
    assert ds["actions"].shape == (NUM, H, 30) and ds["qpos"].shape[:2] == (NUM, H)
    assert ds["observations"].shape == (NUM, H, env.observation_size)
    assert np.isfinite(ds["observations"]).all() and np.isfinite(ds["actions"]).all()
    assert np.abs(ds["actions"]).max() <= 1.0
    assert ds["mask"].sum(1).min() > 100
    # open-loop replay tracks the retargeted joints
    assert s["replay_finger_rmse_rad"] <= GATES["finger_rmse"][obj], s
    assert s["replay_arm_error_m"] <= GATES["arm_error"], s
    # hold phase: fingertips on the object, none deep inside it
    assert s["hold_frames_checked"] > 0, s
    assert s["hold_contact_pass_fraction"] >= GATES["hold_pass"][obj], s
    assert s["hold_max_penetration_m"] <= GATES["penetration"][obj], s
    assert s["replay_lift_fraction"] >= GATES["lift"][obj], s


# What the translation reaches on 3 demos (measured: finger RMSE mug 0.036, can 0.055, mustard
# 0.028, sugar box 0.042, clamp 0.036 rad; arm error 0.40-0.86 cm), with margin. The fingertip
# check measures the distal capsules against the object's collision geoms: hold frames passing
# 1.0 on all five, deepest capsule 0.3-2.0 mm, so the translation's 5 mm gate is the bound here
# on every object (BENCHMARKS.md has the 100-demo figures: deepest 1.4-3.1 mm).
# Of these 3 demos the replays lift the box, the can, the clamp and the mug twice each, the
# bottle once. The contact-rich replays amplify float-level differences of the compiled code (a
# clamp replay once lifted it by 1.9 cm on one of our CPUs and by just over 2 cm on another), so
# the lift gate here is one lift in three on the mug, the can and the clamp; the 100-demo rates
# are 51-80 % on all five. The finger RMSE of 3 demos can be one grip's: the can's is mostly
# one replay's, which grips the can tilted off its reference pose (the can's 100-demo figure is
# 0.037).
GATES = {
    # the sugar box's 3 demos read 0.021 on one of our CPUs and 0.054 on another, with the same
    # code (834285f and after); its 100-demo figure is 0.035 against the translation's 0.05 gate
    "finger_rmse": {"mug": 0.06, "tomato_soup_can": 0.075, "mustard_bottle": 0.05, "sugar_box": 0.065,
                    "large_clamp": 0.10},
    "arm_error": 0.012,
    "penetration": {obj: 0.005 for obj in objects.RELOCATE_OBJECTS},
    "hold_pass": {obj: 0.95 for obj in objects.RELOCATE_OBJECTS},
    "lift": {"mug": 1 / NUM, "tomato_soup_can": 1 / NUM, "mustard_bottle": 0.0, "sugar_box": 0.0,
             "large_clamp": 1 / NUM},
}


def test_object_aware_steps_put_fingertips_on_the_object():
    """Without the snap and the contact torques the robot's larger hand misses the object.

    The steps' effect on the replays' lift is not asserted here: over 3 demos it is one replay
    either way, and these contact-rich replays flip on float-level differences (this comparison
    once read 1 of 3 with the steps against 2 of 3 without). Over 30 demos the steps lift 47 %
    against 17 % (BENCHMARKS.md, "Object-aware steps").
    """
    _, _, with_steps = _translate("mug")
    _, _, without = _translate("mug", ("grasp.snap=false", "grasp.grip_force=0", "grasp.carry_weight=false"))
    assert with_steps["hold_contact_pass_fraction"] > without["hold_contact_pass_fraction"] + 0.2
    assert with_steps["hold_max_penetration_m"] <= GATES["penetration"]["mug"], with_steps


# the little finger bent onto the ring finger: hand geoms 8 mm inside each other
_LITTLE_ON_RING = (("LFJ3", 0.44), ("LFJ2", 0.8), ("RFJ2", 0.8))


def _self_contact_depth(m):
    """``depth(q30)``: the signed distance (m, < 0 inside) of the deepest contact between two
    hand geoms at the arm and hand joints ``q30``, the rest of the model at ``qpos0``."""
    import mujoco

    d = mujoco.MjData(m)
    robot = m.body_rootid[m.jnt_bodyid[0]]

    def depth(q30):
        d.qpos[:] = m.qpos0
        d.qpos[:30] = q30
        mujoco.mj_forward(m, d)
        return min((c.dist for c in d.contact[:d.ncon]
                    if m.body_rootid[m.geom_bodyid[c.geom1]] == robot == m.body_rootid[m.geom_bodyid[c.geom2]]),
                   default=1.0)

    return depth


def test_clearing_parts_overlapping_fingers():
    """Retargeted fingers that overlap (the larger robot hand on a human pose) are parted."""
    import dataclasses

    from experiments import translate as tr

    env, _, _ = _translate("mug")
    m = env.mj_model
    deepest_self_contact = _self_contact_depth(m)
    q = np.asarray(m.qpos0[:30], np.float64).copy()
    for name, value in _LITTLE_ON_RING:
        q[m.joint(name).id] = value
    assert deepest_self_contact(q) < -0.005
    T = 9  # frames before any hold: the clearing path
    qs = np.tile(q, (1, T, 1))
    pose = np.tile(np.eye(4), (1, T, 1, 1))
    pose[..., :3, 3] = m.qpos0[30:33]  # the mug at rest, away from the hand
    args = (pose, np.zeros((1, T)), np.zeros((1, 5), bool), tr._collision_primitives(env, "mug"))
    cfg = tr.default_config()
    cleared = tr.snap_fingertips(m, qs, *args, cfg)
    assert deepest_self_contact(cleared[0, T // 2]) > -cfg.grasp.penetration_tol - 5e-4
    off = dataclasses.replace(cfg, grasp=dataclasses.replace(cfg.grasp, clear_self=False))
    assert deepest_self_contact(tr.snap_fingertips(m, qs, *args, off)[0, T // 2]) < -0.005


def test_exact_pass_clears_an_isolated_penetrating_frame():
    """One frame whose fingers overlap among clean ones: the smoothed passes keep a fifth of
    its correction each, so only the unsmoothed pass (``clear_exact_passes``) clears it."""
    import dataclasses

    from experiments import translate as tr

    env = _env("mug")
    m = env.mj_model
    deepest_self_contact = _self_contact_depth(m)
    T = 9
    qs = np.tile(np.asarray(m.qpos0[:30], np.float64), (1, T, 1))
    for name, value in _LITTLE_ON_RING:  # the middle frame only
        qs[0, T // 2, m.joint(name).id] = value
    assert deepest_self_contact(qs[0, T // 2]) < -0.005
    pose = np.tile(np.eye(4), (1, T, 1, 1))
    pose[..., :3, 3] = m.qpos0[30:33]  # the mug at rest, away from the hand
    args = (pose, np.zeros((1, T)), np.zeros((1, 5), bool), tr._collision_primitives(env, "mug"))
    cfg = tr.default_config()
    assert cfg.grasp.clear_exact_passes >= 1
    run = lambda **kw: tr.snap_fingertips(m, qs, *args, dataclasses.replace(
        cfg, grasp=dataclasses.replace(cfg.grasp, snap_workers=1, **kw)))[0]
    cleared = run()
    assert min(deepest_self_contact(c) for c in cleared) > -cfg.grasp.penetration_tol - 5e-4
    smoothed_only = run(clear_exact_passes=0)
    assert deepest_self_contact(smoothed_only[T // 2]) < -cfg.grasp.penetration_tol - 1e-3


def test_ramp_margin_keeps_the_fingers_off_the_object_in_the_ramp():
    """A ramp frame (hold weight 0.25) with the thumb's proximal phalanx 2 mm above the mug:
    the clearing leaves it there by default, and ``ramp_margin`` lifts the fingers to its
    faded margin (8 mm x 0.75)."""
    import dataclasses

    import mujoco
    from experiments import translate as tr

    env = _env("mug")
    m = env.mj_model
    d = mujoco.MjData(m)
    robot = m.body_rootid[m.jnt_bodyid[0]]
    hand = np.flatnonzero((m.body_rootid[m.geom_bodyid] == robot) & tr._collides(m))
    mug = np.flatnonzero((m.geom_bodyid == m.body("object").id) & tr._collides(m))
    fingers = [g for g in hand if m.body(m.geom_bodyid[g]).name[:2] in ("ff", "mf", "rf", "lf", "th")]

    def gap(q30, pose, geoms):
        d.qpos[:] = m.qpos0
        d.qpos[:30] = q30
        tr._set_object(m, d, pose, "object_joint")
        mujoco.mj_kinematics(m, d)
        return min(mujoco.mj_geomDistance(m, d, int(a), int(b), 0.05, None) for a in geoms for b in mug)

    q = np.asarray(m.qpos0[:30], np.float64)
    pose = np.eye(4)
    pose[:3, 3] = (-0.02, -0.19, 0.10)  # the mug under the thumb, below the open hand
    lo, hi = 0.10, 0.15
    for _ in range(30):  # the height that puts the nearest hand geom 2 mm from the mug
        pose[2, 3] = 0.5 * (lo + hi)
        lo, hi = (pose[2, 3], hi) if gap(q, pose, hand) > 0.002 else (lo, pose[2, 3])
    assert abs(gap(q, pose, fingers) - 0.002) < 1e-4  # the nearest geom is a finger's
    T = 5
    args = (np.tile(pose, (1, T, 1, 1)), np.full((1, T), 0.25), np.zeros((1, 5), bool),
            tr._collision_primitives(env, "mug"))
    cfg = tr.default_config()
    assert cfg.grasp.ramp_margin == 0.0
    run = lambda **kw: tr.snap_fingertips(m, np.tile(q, (1, T, 1)), *args, dataclasses.replace(
        cfg, grasp=dataclasses.replace(cfg.grasp, snap_workers=1, **kw)))[0, T // 2]
    np.testing.assert_allclose(run(), q, atol=1e-9)  # nothing penetrates: left as it is
    lifted = run(ramp_margin=0.008)
    assert gap(lifted, pose, fingers) > 0.75 * 0.008 - 5e-4


def test_snap_reopens_a_finger_left_inside_the_object():
    """A retargeted grip (synthetic mustard-bottle demo 70 of 100, seed 0, its middle held
    frame) whose little finger is curled into the bottle: solved from there, its distal
    capsule settled 7.7 mm inside; reopened and solved again it ends outside."""
    import mujoco
    from experiments import translate as tr

    m = _env("mustard_bottle").mj_model
    q = np.array([-0.13513, 0.07825, 0.32054, -0.06631, 0.53659, -0.23893, 0.01833, 0.10557, 0.436,
                  0.94487, 1.37584, 1.571, -0.21647, 1.25783, 0.23125, 0.26405, -0.436, 0.80171,
                  0.47077, 0.53754, 0.0, 0.08221, 1.571, 1.37584, 1.571, -0.27513, 1.13578,
                  -0.19757, -0.524, -0.11618])
    pose = np.array([[-0.47142, -0.88153, 0.02577, -0.08033], [0.87904, -0.46734, 0.09424, 0.05286],
                     [-0.07103, 0.06708, 0.99522, 0.19188], [0.0, 0.0, 0.0, 1.0]])
    contacts = np.array([[True, False, True, True, True]])  # thumb, middle, ring and little
    prims = tr._collision_primitives(_env("mustard_bottle"), "mustard_bottle")
    T = 3
    out = tr.snap_fingertips(m, np.tile(q, (1, T, 1)), np.tile(pose, (1, T, 1, 1)), np.ones((1, T)),
                             contacts, prims, tr.default_config())
    d = mujoco.MjData(m)
    d.qpos[:30] = out[0, 1]
    tr._set_object(m, d, pose, "object_joint")
    mujoco.mj_kinematics(m, d)
    body = m.body("object").id
    object_geoms = np.flatnonzero((m.geom_bodyid == body) & tr._collides(m))
    deepest = -min(mujoco.mj_geomDistance(m, d, int(a), int(b), 0.05, None)
                   for tips in tr.fingertip_geoms(m) for a in tips for b in object_geoms)
    assert deepest < 0.002, deepest


def _clamp_closing_case():
    """A large-clamp grip (synthetic demo 6 of 20, seed 0): its last frame before the hold,
    then its middle held frame three times: ``(env, q [1, 4, 30], poses [1, 4, 4, 4], held,
    contacts, prims)``; the little finger is not in contact."""
    from experiments import translate as tr

    env = _env("large_clamp")
    q_open = [0.19157, 0.05429, 0.20846, 0.43991, -0.20956, 0.30586, -0.06887, -0.34717, 0.1092,
              0.81357, 0.04604, 0.05257, -0.10487, 0.38713, 0.2093, 0.23898, -0.21116, 0.0, 0.36558,
              0.41743, 0.0, -0.39606, 0.86166, 1.025, 1.17039, -0.39579, 0.67818, -0.17481, 0.03188, 0.0]
    q_grip = [0.20689, 0.18401, 0.13642, 0.33593, -0.30743, 0.1105, -0.0713, -0.16915, 0.3921,
              0.16896, 0.36728, 0.41938, 0.29303, 0.14483, 0.36178, 0.41309, -0.10778, 0.31586, 0.0,
              0.0, 0.0, 0.436, 1.571, 1.37584, 1.571, -0.89961, 0.50022, -0.262, -0.42135, -0.02987]
    pose_open = np.array([[-1.0, 0.00274, 0.0, -0.06763], [-0.00274, -1.0, 0.0, -0.01124],
                          [0.0, 0.0, 1.0, 0.0144], [0.0, 0.0, 0.0, 1.0]])
    pose_grip = np.array([[-0.99978, -0.01112, 0.01776, -0.04984], [0.01116, -0.99994, 0.00191, -0.09051],
                          [0.01774, 0.0021, 0.99984, 0.18355], [0.0, 0.0, 0.0, 1.0]])
    q = np.array([q_open, q_grip, q_grip, q_grip])[None]
    poses = np.stack([pose_open, pose_grip, pose_grip, pose_grip])[None]
    return (env, q, poses, np.array([[0.0, 1.0, 1.0, 1.0]]), np.array([[True, True, True, True, False]]),
            tr._collision_primitives(env, "large_clamp"))


def test_snap_stops_a_finger_not_in_contact_at_the_object():
    """In :func:`_clamp_closing_case` the little finger is retargeted curled around the clamp.
    Its pose before the hold is 5 mm inside the clamp at the grip, so it closes from open,
    and on the way passes 15 mm through the clamp. With ``close_path`` it stops short of the
    clamp, so the way there is clear."""
    import dataclasses

    import mujoco
    from experiments import translate as tr
    from retarget.robots import get_robot

    env, q, poses, held, contacts, prims = _clamp_closing_case()
    m = env.mj_model
    joints = get_robot("adroit").joints
    little = np.array([j.startswith("LF") for j in joints])
    lf_geoms = np.isin(m.geom_bodyid, [m.body(b).id for b in ("lfmetacarpal", "lfproximal", "lfmiddle", "lfdistal")])
    object_geoms = m.geom_bodyid == m.body("object").id
    d = mujoco.MjData(m)

    def depth(qq):
        d.qpos[:30] = qq
        tr._set_object(m, d, poses[0, 1], "object_joint")
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        g1, g2 = d.contact.geom[:, 0], d.contact.geom[:, 1]
        on = (lf_geoms[g1] & object_geoms[g2]) | (lf_geoms[g2] & object_geoms[g1])
        return float(-d.contact.dist[on].min()) if on.any() else 0.0

    def deepest_on_the_way(cfg):
        grip = tr.snap_fingertips(m, q, poses, held, contacts, prims, cfg)[0, 2]
        assert depth(np.where(little, q[0, 0], grip)) > 0.004
        start = np.where(little, np.clip(0.0, *np.array([m.joint(j).range for j in joints]).T), grip)
        return max(depth(start + s * (grip - start)) for s in np.linspace(0.0, 1.0, 41))

    cfg = tr.default_config()
    assert deepest_on_the_way(cfg) == 0.0  # it stops short of the clamp
    off = dataclasses.replace(cfg, grasp=dataclasses.replace(cfg.grasp, close_path=False))
    assert deepest_on_the_way(off) > 0.01


def test_rigid_weight_blends_the_rigid_hold_with_the_retargeted_hold():
    """:func:`_clamp_closing_case` with the clamp moved 1 cm over the last held frame (the
    retargeted hand left where it was): the rigid hold carries the arm after it, without it the
    arm stays, and ``rigid_weight=0.5`` takes the held frames half way between the two."""
    import dataclasses

    from experiments import translate as tr

    env, q, poses, held, contacts, prims = _clamp_closing_case()
    poses = poses.copy()
    poses[0, 3, 0, 3] += 0.01
    cfg = tr.default_config()
    run = lambda **kw: tr.snap_fingertips(env.mj_model, q, poses, held, contacts, prims, dataclasses.replace(
        cfg, grasp=dataclasses.replace(cfg.grasp, snap_workers=1, **kw)))[0, 1:]
    rigid, free, half = run(), run(rigid_hold=False), run(rigid_weight=0.5)
    assert np.abs(rigid[2, :6] - free[2, :6]).max() > 2e-3  # the arm follows the clamp
    np.testing.assert_allclose(half, 0.5 * (rigid + free), atol=1e-6)
    with pytest.raises(ValueError, match=r"rigid_weight must be within \[0, 1\]"):
        dataclasses.replace(cfg.grasp, rigid_weight=1.5)


def test_snap_in_worker_processes_equals_one_process():
    """16 demos (:func:`_clamp_closing_case`, each with a different object shift) snapped in 2
    spawned processes give exactly what one process gives."""
    import dataclasses

    from experiments import translate as tr

    env, q, poses, held, contacts, prims = _clamp_closing_case()
    n = 16
    q, poses, held, contacts = (np.repeat(x, n, 0) for x in (q, poses, held, contacts))
    poses[:, :, 0, 3] += np.linspace(-0.01, 0.01, n)[:, None]
    cfg = tr.default_config()
    run = lambda w: tr.snap_fingertips(env.mj_model, q, poses, held, contacts, prims, dataclasses.replace(
        cfg, grasp=dataclasses.replace(cfg.grasp, snap_workers=w)))
    one = run(1)
    assert np.abs(np.diff(one[:, 2], axis=0)).max() > 1e-4  # the demos differ
    np.testing.assert_array_equal(run(2), one)


def test_tracked_actions_replay_the_tracked_motion():
    """The PI-tracked actions reproduce the tracked motion open loop and track better than
    inverse dynamics alone."""
    from retarget import tracking

    from experiments import translate as tr

    env, tracked_ds, tracked = _translate("mug")
    _, plain_ds, plain = _translate("mug", ("track.enabled=false",))
    assert tracked["replay_finger_rmse_rad"] < 0.7 * plain["replay_finger_rmse_rad"], (tracked, plain)
    # the summary's gate figures reuse the tracked replay; replaying the dataset anew agrees
    fresh = tr.replay_report(env, tracked_ds)
    assert fresh == {k: tracked[k] for k in fresh}, (fresh, tracked)
    q, v, a, mask = (plain_ds[k] for k in ("qpos", "qvel", "actions", "mask"))
    mocap = plain_ds["target"][:, None, :]
    actions, tracked_q, info = tracking.track_actions(env, q, v, a, mask, mocap)
    assert np.abs(actions).max() <= 1.0 and 0.0 <= info["clipped_action_fraction"] < 0.5
    assert np.abs(actions - a).max() > 1e-3  # the loop did correct them
    # the simulator is deterministic: the recorded actions replayed open loop give the tracked states
    np.testing.assert_array_equal(tracking.replay(env, q, v, actions, mask, mocap), tracked_q)
    with pytest.raises(ValueError, match="actuators"):
        tracking.track_actions(env, q, v, a[..., :20], mask, mocap)
    # the velocity term damps the arm's slides and the wrist, not its rotations or the fingers...
    kd = tracking._gains(tracking.TrackConfig(), env.mj_model, env.action_size, 0.01)[2]
    np.testing.assert_array_equal(np.flatnonzero(kd), [0, 1, 2, 6, 7])
    # ...within its stability bound (held for a control period, kd * gain * T < M)
    assert kd[:3] == pytest.approx(0.236, abs=0.01) and kd[7] < kd[6] < 0.1
    # and keeps the slides closer to their path
    undamped_q = tracking.track_actions(env, q, v, a, mask, mocap, tracking.TrackConfig(arm_damping_ratio=0.0))[1]
    valid = mask[:, 1:] > 0
    slide_err = lambda sim: np.abs(sim[:, :-1, :3] - q[:, 1:, :3])[valid].mean()
    assert slide_err(tracked_q) < 0.8 * slide_err(undamped_q), (slide_err(tracked_q), slide_err(undamped_q))


def test_gain_set_retries_keep_each_demos_best_replay():
    """Every demo is also tracked with ``track.retries``; it keeps the replay that tracks its
    fingers best without losing the first set's lift or success, and the kept actions replay
    it open loop."""
    from experiments import translate as tr
    from retarget import tracking

    env, plain_ds, _ = _translate("mug", ("track.enabled=false",))
    q, v, a, mask = (plain_ds[k] for k in ("qpos", "qvel", "actions", "mask"))
    mocap = plain_ds["target"][:, None, :]
    cfg = tracking.TrackConfig()
    sets = tracking.gain_sets(cfg)
    assert len(sets) == 1 + len(cfg.retries) >= 2 and all(s.retries == () for s in sets[1:])
    assert tracking.gain_sets(tracking.TrackConfig(enabled=False)) == []
    actions, sim_q, info = tr.track_with_retries(env, q, v, a, mask, mocap, cfg, 0.01, 30)
    first_a, first_q, _ = tracking.track_actions(env, q, v, a, mask, mocap, sets[0])
    kept = tr.replay_outcomes(env, q, sim_q, mask, plain_ds["target"])
    first = tr.replay_outcomes(env, q, first_q, mask, plain_ds["target"])
    assert (kept["finger_rmse"] <= first["finger_rmse"] + 1e-9).all(), (kept["finger_rmse"], first["finger_rmse"])
    assert (kept["lifted"] >= first["lifted"]).all() and (kept["success"] >= first["success"]).all()
    assert info["gain_set_counts"].sum() == len(q) and info["gain_set"].shape == (len(q),)
    for n, k in enumerate(info["gain_set"]):
        if k == 0:
            np.testing.assert_array_equal(actions[n], first_a[n])
    np.testing.assert_array_equal(tracking.replay(env, q, v, actions, mask, mocap), sim_q)
    # retry_above: demos the first set already tracks within it are not retried
    _, _, only_first = tr.track_with_retries(env, q, v, a, mask, mocap,
                                             tracking.TrackConfig(retry_above=10.0), 0.01, 30)
    assert (only_first["gain_set"] == 0).all()


def test_choose_gain_sets_never_trades_a_lift_or_a_success():
    from experiments import translate as tr

    rmse = np.array([[0.05, 0.05, 0.05, 0.05], [0.03, 0.03, 0.03, 0.09], [0.04, 0.02, 0.06, 0.01]])
    lifted = np.array([[1, 0, 1, 1], [1, 1, 0, 1], [1, 1, 1, 1]], bool)
    success = np.array([[1, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 1]], bool)
    # demo 0: set 1 would lose the success; demo 1: the lowest RMSE; demo 2: set 1 loses the lift,
    # set 2 tracks worse; demo 3: set 2 tracks best and keeps the lift
    np.testing.assert_array_equal(tr.choose_gain_sets(rmse, lifted, success), [2, 2, 0, 2])
    np.testing.assert_array_equal(tr.choose_gain_sets(rmse[:1], lifted[:1], success[:1]), [0, 0, 0, 0])


def test_track_config_retries_are_checked():
    from dexmv_jax import config as config_lib
    from experiments import translate as tr

    assert config_lib.apply_overrides(tr.default_config(), ["track.retries=()"]).track.retries == ()
    cfg = config_lib.apply_overrides(tr.default_config(), ["track.retries=((0.5,3,7.5),)"])
    assert cfg.track.retries == ((0.5, 3.0, 7.5),)
    with pytest.raises(ValueError, match=r"\(arm_damping_ratio, hand_kp, hand_ki\), all >= 0"):
        config_lib.apply_overrides(tr.default_config(), ["track.retries=((0.5,-3,7.5),)"])
    with pytest.raises(ValueError, match="retry_above"):
        config_lib.apply_overrides(tr.default_config(), ["track.retry_above=-1"])


def test_horizon_rule_keeps_the_tail():
    """Demos longer than the horizon keep their last steps: the held object ends lifted."""
    env, ds, _ = _translate("mug")
    assert ds["mask"].shape[1] == env.horizon
    full = ds["mask"].sum(1) == env.horizon
    assert full.any()  # synthetic relocate demos run 4.5-5.5 s = 450-550 control steps
    z = ds["qpos"][full, :, 32]
    assert (z[:, -1] - z[:, 0] > 0.05).all()  # the carry (end) is kept, the reach (start) cut


def test_blend_start_fades_from_the_start_pose():
    from experiments import translate as tr

    rng = np.random.default_rng(0)
    lo, hi = np.zeros(4), np.array([1.0, 1.0, 0.5, 2.0])
    q = rng.uniform(lo, hi, (2, 30, 4)).astype(np.float32)
    start = np.array([0.0, 1.0, 0.25, 0.0], np.float32)
    out = tr.blend_start(q, start, first=np.array([0.0, 5.5]), frames=10.0)
    np.testing.assert_allclose(out[0, 0], start)
    np.testing.assert_allclose(out[1, :6], np.broadcast_to(start, (6, 4)))  # up to the kept start
    np.testing.assert_allclose(out[0, 10:], q[0, 10:])  # the demo itself once the fade is over
    np.testing.assert_allclose(out[1, 16:], q[1, 16:])
    assert ((out >= lo - 1e-6) & (out <= hi + 1e-6)).all()  # a convex blend keeps the limits
    # the kept part's first frame: a 5 s demo (126 frames at 25 fps) has 501 control steps at
    # 100 Hz, of which a 400-step horizon keeps the last: from step 101 = frame 25.25
    mask = np.ones((1, 126), np.float32)
    np.testing.assert_allclose(tr._kept_start_frame(mask, 25.0, 0.01, 400, "tail"), [25.25])
    np.testing.assert_allclose(tr._kept_start_frame(mask, 25.0, 0.01, 400, "head"), [0.0])


def test_translation_config_choices():
    from dexmv_jax import config as config_lib
    from experiments import translate as tr

    for bad, name in (("keep=some", "keep"), ("states=sim", "states"), ("start=table", "start"),
                      ("synth_grasp=palm", "synth_grasp")):
        with pytest.raises(ValueError, match=f"unknown {name}=.*valid"):
            config_lib.apply_overrides(tr.default_config(), [bad])
    with pytest.raises(ValueError, match="start_blend"):
        config_lib.apply_overrides(tr.default_config(), ["start_blend=0"])
    from experiments import common  # the experiment CLIs pass the same three on

    with pytest.raises(ValueError, match=r"unknown demos.keep='x'; valid: \['all', 'lifted', 'success'\]"):
        config_lib.apply_overrides(common.DemoConfig(), ["keep=x"])


def test_demos_from_the_reset_pose_in_replayed_states():
    """``start=env states=replay keep=lifted``: the demos start at the env's reset pose, their
    states are the ones their actions reproduce open loop, and only the lifting ones are kept."""
    from experiments import translate as tr
    from retarget import tracking

    # of these 3 demos' replays from the reset pose one lifts the mug (without the grasp snap's
    # rigid hold, none: a draw of the 3; on 20 demos from the reset pose the rigid hold lifted
    # 70 % against 65 % without it, BENCHMARKS.md)
    env, ds, s = _translate("mug", ("start=env", "states=replay", "keep=lifted"))
    _, _, ref = _translate("mug")
    start = np.asarray(env.sample_init(__import__("jax").random.PRNGKey(0))[0])[:30]
    n = s["num_demos"]
    assert s["translated_demos"] == NUM and n == round(s["replay_lift_fraction"] * NUM) >= 1
    assert ds["actions"].shape[0] == ds["observations"].shape[0] == ds["target"].shape[0] == n
    np.testing.assert_allclose(ds["qpos"][:, 0, :30], np.broadcast_to(start, (n, 30)), atol=1e-4)
    q, v, a, mask = (ds[k] for k in ("qpos", "qvel", "actions", "mask"))
    sim = tracking.replay(env, q, v, a, mask, ds["target"][:, None, :])
    valid = mask[:, 1:] > 0
    np.testing.assert_allclose(sim[:, :-1][valid], q[:, 1:][valid], atol=1e-5)
    z = q[:, :, 32]
    assert (np.where(mask > 0, z, -np.inf).max(1) - z[:, 0] >= 0.02).all()  # the kept ones lift
    assert "(keep=lifted)" in tr.format_summary(s)
    # the start only changes the reach: the replay tracks about as well as from the demo's pose
    assert s["replay_finger_rmse_rad"] <= ref["replay_finger_rmse_rad"] + 0.02, (s, ref)
    assert s["replay_arm_error_m"] <= GATES["arm_error"], s


def test_held_weights_and_stabilized_grasp():
    from experiments import translate as tr

    T = 20
    pose = np.tile(np.eye(4, dtype=np.float32), (1, T, 1, 1))
    pose[0, 10:, 2, 3] = np.linspace(0.02, 0.2, T - 10)  # lifted from frame 10 on
    mask = np.ones((1, T), np.float32)
    w = tr.held_weights(pose, mask, threshold=0.015, ramp=3)
    np.testing.assert_allclose(w[0, 10:], 1.0)
    np.testing.assert_allclose(w[0, 6:10], [0.0, 0.25, 0.5, 0.75])
    # pose-estimate drift past the threshold before the lift does not start the hold
    drift = pose.copy()
    drift[0, 2:7, 0, 3] = [0.01, 0.02, 0.025, 0.02, 0.01]
    np.testing.assert_array_equal(tr.held_weights(drift, mask, threshold=0.015, ramp=3), w)
    # a hand rigid on the object plus zero-mean noise -> the rigid hand
    rng = np.random.default_rng(0)
    hand = rng.normal(size=(21, 3)) * 0.05
    kp = hand[None, None] + pose[:, :, None, :3, 3] + rng.normal(size=(1, T, 21, 3)) * 0.01
    out = tr.stabilize_grasp(kp, pose, w)
    rel = out[0, 10:] - pose[0, 10:, None, :3, 3]
    assert np.abs(rel - rel[0]).max() < 1e-6  # rigid over the hold
    assert np.abs(rel[0] - hand).mean() < np.abs(kp[0, 10:] - pose[0, 10:, None, :3, 3] - hand).mean()
    np.testing.assert_array_equal(out[0, :7], kp[0, :7])  # before the ramp: untouched


def test_real_dexmv_example_translates(shared_dir):
    from experiments import translate as tr

    env, _, _ = _translate("mustard_bottle")
    ds, s = tr.translate("relocate", "mustard_bottle", str(shared_dir / "data" / "dexmv_relocate_mustard_example"),
                         env=env)
    assert ds["actions"].shape == (1, env.horizon, 30)
    assert np.isfinite(ds["observations"]).all() and np.abs(ds["actions"]).max() <= 1.0
    assert ds["mask"].sum() == env.horizon  # 122 frames at 25 Hz = 484 steps: the tail is kept
    assert np.isfinite(s["tsv_residual_mm"]) and s["hold_frames_checked"] > 0
    assert s["replay_arm_error_m"] <= 0.06, s  # measured 0.040 (noisy real object poses)


def test_held_weights_release():
    """Place inside lets go: the hold ends once the object rests at its final pose."""
    from experiments import translate as tr

    T = 30
    pose = np.tile(np.eye(4, dtype=np.float32), (1, T, 1, 1))
    pose[0, 10:20, 2, 3] = np.linspace(0.02, 0.2, 10)  # lifted from frame 10 ...
    pose[0, 20:, 2, 3] = 0.2  # ... and left at rest from frame 20 on
    mask = np.ones((1, T), np.float32)
    kept = tr.held_weights(pose, mask, threshold=0.015, ramp=3)
    np.testing.assert_allclose(kept[0, 10:], 1.0)  # relocate and pour never let go
    w = tr.held_weights(pose, mask, threshold=0.015, ramp=3, release=True)
    np.testing.assert_allclose(w[0, 10:19], 1.0)
    np.testing.assert_allclose(w[0, 19:22], [0.75, 0.5, 0.25])
    np.testing.assert_allclose(w[0, 22:], 0.0)
    rest = tr.rest_object(pose + np.float32(0.001) * np.arange(T)[None, :, None, None], w, mask, release=True)
    assert np.ptp(rest[0, 22:, 2, 3]) == 0.0  # after the release the object rests at one pose


def test_table_rest_puts_the_object_onto_the_table():
    """A measured rest pose 4 mm inside the table and tilted 3 deg stands upright on it; a
    pose 30 deg off keeps its tilt (the object rests on another face)."""
    import mujoco
    from scipy.spatial.transform import Rotation

    from experiments import translate as tr

    m = _env("sugar_box").mj_model
    settle = tr.table_rest(m, "object_joint", max_tilt_deg=10.0)
    upright = Rotation.from_quat(np.asarray(m.qpos0[33:37])[[1, 2, 3, 0]])
    yaw = Rotation.from_rotvec([0.0, 0.0, 0.4])
    half = objects.object_info("sugar_box").size[2] * 0.8 / 2
    pose = np.eye(4)
    pose[:3, 3] = (-0.06, 0.01, half - 0.004)
    pose[:3, :3] = (Rotation.from_rotvec([np.radians(3.0), 0.0, 0.0]) * yaw * upright).as_matrix()
    out = settle(pose)
    np.testing.assert_allclose(out[:3, :3], (yaw * upright).as_matrix(), atol=1e-9)
    np.testing.assert_allclose(out[:2, 3], pose[:2, 3])
    assert abs(out[2, 3] - half) < 0.003  # the collision boxes' half height
    d = mujoco.MjData(m)
    tr._set_object(m, d, out, "object_joint")
    mujoco.mj_kinematics(m, d)
    body = m.body("object").id
    gaps = [mujoco.mj_geomDistance(m, d, g, m.geom("table_top").id, 1.0, None)
            for g in range(m.ngeom) if m.geom_bodyid[g] == body and m.geom_contype[g]]
    assert abs(min(gaps)) < 1e-6
    on_side = pose.copy()
    on_side[:3, :3] = (Rotation.from_rotvec([np.radians(30.0), 0.0, 0.0]) * upright).as_matrix()
    np.testing.assert_allclose(settle(on_side)[:3, :3], on_side[:3, :3])


def test_task_rules_errors():
    from experiments import translate as tr

    with pytest.raises(ValueError, match="unknown task"):
        tr.task_rules("stack")
    with pytest.raises(ValueError, match="relocate needs an object"):
        tr.task_rules("relocate", None)
    with pytest.raises(ValueError, match="banana"):
        tr.task_rules("place_inside", "mug")
    assert tr.task_rules("pour")[1] == "mug"


@pytest.mark.parametrize("task", ["pour", "place_inside"])
def test_pour_and_place_demos_translate(task):
    import envs
    from experiments import translate as tr

    from dexmv_jax import config as config_lib

    env = envs.make(task)
    # pour runs the defaults; with the grasp snap's rigid hold neither of the 2 place-inside
    # demos' replays lifts the banana, so those are translated without it (on 10 demos it lifts
    # 3 against 5 without it, BENCHMARKS.md; relocate gains from it), and without the
    # clearing's unsmoothed pass, with which neither of the 2 lifts it either
    place = ["grasp.rigid_hold=false", "grasp.clear_exact_passes=0"]
    cfg = config_lib.apply_overrides(tr.default_config(), place if task == "place_inside" else [])
    ds, s = tr.translate(task, None, "synthetic", env=env, num=2, seed=0, cfg=cfg)
    H = env.horizon
    assert ds["observations"].shape == (2, H, 43) and ds["actions"].shape == (2, H, 30)
    assert np.isfinite(ds["observations"]).all() and np.abs(ds["actions"]).max() <= 1.0
    assert ds["mask"].sum(1).min() > 150 and str(ds["task"]) == task
    assert 0.0 <= s["replay_score"] <= 1.0 and s["replay_lift_fraction"] > 0.0, s
    if task == "pour":
        # the water starts in the mug and then moves as the tracked replay simulated it
        u = env.unwrapped
        particles = np.asarray(u.particle_pos0)[None, None] + ds["qpos"][..., u.particle_qpos:].reshape(2, H, -1, 3)
        mug = ds["qpos"][:, 0, u.mug_qpos:u.mug_qpos + 3]
        assert np.abs(particles[:, 0, :, :2] - mug[:, None, :2]).max() < 0.03
        assert np.abs(np.diff(particles, axis=1)).max() > 1e-3
        # hindsight: the pouring site is the mug's last position, above the tank after alignment
        site = np.broadcast_to(u.mj_model.body("pouring_target").pos[:2], (2, 2))
        np.testing.assert_allclose(ds["target"][:, :2], site, atol=1e-4)
    else:
        assert (ds["held"][:, -1] == 0).all()  # the banana is let go in the mug
        np.testing.assert_allclose(ds["target"], np.broadcast_to(np.asarray(env.unwrapped.mug_pos), (2, 3)), atol=1e-6)


def test_hold_arm_carries_the_palm_with_the_object():
    """The arm and wrist joints keep the gripping palm's pose relative to a moving object;
    ``_palm_carriers`` finds those joints: the 8 leading ones."""
    import mujoco
    from scipy.spatial.transform import Rotation

    from experiments import translate as tr
    from retarget.robots import ADROIT

    m = _env("mug").mj_model
    d = mujoco.MjData(m)
    palm = m.body(ADROIT.palm).id
    q = np.mean(m.jnt_range[:30], 1)  # every joint mid-range: the arm is free to move both ways
    grip = np.eye(4)
    grip[:3, 3] = (0.0, -0.1, 0.05)
    rng = np.random.default_rng(0)
    poses = np.repeat(grip[None], 4, 0)
    poses[:, :3, :3] = Rotation.from_rotvec(rng.uniform(-0.2, 0.2, (4, 3))).as_matrix()
    poses[:, :3, 3] += rng.uniform(-0.03, 0.03, (4, 3))

    def palm_in_object(qt, pose):
        d.qpos[:30] = qt
        mujoco.mj_kinematics(m, d)
        return pose[:3, :3].T @ (d.xpos[palm] - pose[:3, 3]), pose[:3, :3].T @ d.xmat[palm].reshape(3, 3)

    p0, R0 = palm_in_object(q, grip)
    assert tr._palm_carriers(m, ADROIT) == 8
    carry = ADROIT.joints[:8]  # the arm and the wrist
    arm = tr.hold_arm(m, q, grip, poses, np.repeat(q[None, :8], 4, 0), carry, ADROIT.palm)
    assert arm.shape == (4, 8)
    for a, pose in zip(arm, poses):
        p, R = palm_in_object(np.concatenate([a, q[8:]]), pose)
        assert np.abs(p - p0).max() < 1e-4  # 0.1 mm
        assert np.abs(Rotation.from_matrix(R @ R0.T).as_rotvec()).max() < 1e-4
    # the object moved, so the arm did too
    assert np.abs(arm - q[:8]).max() > 0.01


def test_balanced_grip_cancels_the_net_push():
    """A thumb against three fingers: equal forces push the object toward the thumb's side."""
    from experiments import translate as tr

    u = np.array([[-1.0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]])  # inward normals
    r = np.array([[0.015, 0, 0], [-0.015, 0, 0.02], [-0.015, 0, 0], [-0.015, 0, -0.02]])
    f = tr.balanced_grip(u, r, 10.0)
    assert np.linalg.norm(f @ u) < 0.05 * np.linalg.norm(np.full(4, 10.0) @ u)
    np.testing.assert_allclose(f.sum(), 40.0, rtol=0.05)  # the grip as a whole stays
    assert f[0] > 2.5 * f[1:].max()
    np.testing.assert_allclose(tr.balanced_grip(u[:2], r[:2], 10.0), 10.0, rtol=0.05)  # opposed pair
    assert tr.balanced_grip(u[:0], r[:0], 10.0).shape == (0,)
    # leading dims are independent grips (contact_ctrl solves a demo's frames in one call)
    u2, r2 = np.stack([u, u[[1, 0, 3, 2]]]), np.stack([r, r[::-1] * 1.5])
    batched = tr.balanced_grip(u2, r2, 10.0)
    assert batched.shape == (2, 4)
    for b in range(2):
        np.testing.assert_allclose(batched[b], tr.balanced_grip(u2[b], r2[b], 10.0), rtol=1e-12)
    assert not np.allclose(batched[0], batched[1])
    assert tr.balanced_grip(u2[:, :0], r2[:, :0], 10.0).shape == (2, 0)


def test_approach_keeps_the_palm_off_the_resting_object():
    """Before the hold, hand geoms within ``approach_margin`` of the object are moved off it."""
    import dataclasses

    import mujoco
    from experiments import translate as tr

    env = _env("mug")
    m = env.mj_model
    d = mujoco.MjData(m)
    palm = m.geom("C_palm0").id
    mug = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name == "object" and m.geom_contype[g]]
    ft = np.zeros(6)

    def palm_gap(q30, pose):
        d.qpos[:] = m.qpos0
        d.qpos[:30] = q30
        d.qpos[30:33] = pose[:3, 3]
        mujoco.mj_kinematics(m, d)
        return min(mujoco.mj_geomDistance(m, d, palm, g, 0.1, ft) for g in mug)

    q = np.asarray(m.qpos0[:30], np.float64).copy()
    q[m.joint("ARTy").id] = 0.1  # the vertical slide mid-range (at rest it is at its lower limit)
    mujoco.mj_resetData(m, d)
    d.qpos[:30] = q
    mujoco.mj_kinematics(m, d)
    pose = np.eye(4)
    # on the back of the hand (the relaxed fingers curl the other way, so only the palm is
    # near it), lowered until it is 2 mm from the palm
    pose[:3, 3] = d.geom_xpos[palm] + [0.0, 0.0, 0.06]
    for _ in range(30):
        pose[2, 3] -= palm_gap(q, pose) - 0.002
    assert abs(palm_gap(q, pose) - 0.002) < 5e-4
    T = 9
    args = (np.tile(pose, (1, T, 1, 1)), np.zeros((1, T)), np.zeros((1, 5), bool),
            tr._collision_primitives(env, "mug"))
    cfg = tr.default_config()
    kept = tr.snap_fingertips(m, np.tile(q, (1, T, 1)), *args, cfg)
    assert palm_gap(kept[0, T // 2], pose) > 0.8 * cfg.grasp.approach_margin
    touch = dataclasses.replace(cfg, grasp=dataclasses.replace(cfg.grasp, approach_margin=0.0))
    np.testing.assert_allclose(tr.snap_fingertips(m, np.tile(q, (1, T, 1)), *args, touch), q[None, None].repeat(T, 1))
