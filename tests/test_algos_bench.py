"""The training-throughput benchmark runs end to end on the toy env and prints its table."""

from __future__ import annotations

import json

import numpy as np

import pytest

from benchmarks import bench_train

pytestmark = pytest.mark.slow


def test_bench_train_prints_throughput_table(tmp_path, capsys):
    out = tmp_path / "rows.json"
    rows = bench_train.main(
        ["--env", "toy-pointmass", "--algo", "dapg", "--num-traj", "8", "--iters", "1", "--num-demos", "4", "--json", str(out)]
    )
    table = capsys.readouterr().out
    assert "| env | algo | traj x T |" in table and "| toy-pointmass | dapg | 8 x 50 |" in table
    assert [r["algo"] for r in rows] == ["dapg"]
    for r in rows:
        # the rates come from the timed calls; physics alone against the whole iteration is not
        # compared, since two single timed calls on a loaded machine can come out either way
        assert r["env_steps_per_s"] == pytest.approx(8 * 50 / r["iteration_s"])
        assert r["env_steps_per_s"] > 0 and r["physics_steps_per_s"] > 0
        assert 0.0 <= r["physics_share"] and 0.0 <= r["update_share"] <= 1.0
    assert json.loads(out.read_text()) == rows


def test_bench_train_rejects_unknown_algo():
    with pytest.raises(SystemExit, match="choose among"):
        bench_train.main(["--env", "toy-pointmass", "--algo", "ppo"])


def test_target_following_separates_following_from_a_fixed_carry():
    from benchmarks import bench_target_following as btf

    rng = np.random.default_rng(0)
    target = rng.uniform([-0.3, -0.15, 0.15], [0.1, 0.15, 0.25], (50, 3))
    lift = np.full(50, 0.12)
    lift[:10] = 0.0  # not lifted: left out of the slopes
    follows = btf.following(target + 0.01 * rng.normal(size=(50, 3)), target, lift, np.ones(50), 0.05)
    fixed = btf.following(np.tile([-0.13, 0.07, 0.2], (50, 1)) + 0.01 * rng.normal(size=(50, 3)),
                          target, lift, np.zeros(50), 0.05)
    assert follows["lifted"] == fixed["lifted"] == 0.8
    for axis in "xyz":
        assert abs(follows[f"slope {axis}"] - 1.0) < 0.2 and follows[f"corr {axis}"] > 0.9
        assert abs(fixed[f"slope {axis}"]) < 0.2
    assert follows["success among lifted"] == 1.0 and fixed["success among lifted"] == 0.0


def test_bench_contact_cost_times_policy_states(capsys):
    from benchmarks import bench_contact_cost

    policy = "results/relocate-mug-dapg-envreplay-norm-s1-450/policy.npz"
    rows = bench_contact_cost.main(["--obj", "mug", "--policy", policy, "--episodes", "2",
                                    "--at", "0", "30", "--noslip", "20", "0", "--steps", "10",
                                    "--repeats", "1"])
    table = capsys.readouterr().out
    assert "| env step | contacts after the timed steps | noslip 20 | noslip 0 | noslip 20 x |" in table
    assert [r["step"] for r in rows] == [0, 30]
    for r in rows:
        assert set(r["rate"]) == {20, 0} and min(r["rate"].values()) > 0
        assert r["cost"][20] == pytest.approx(r["rate"][0] / r["rate"][20])
    # By env step 30 the policy's hand is at the mug and the mug rests on the table.
    assert rows[1]["contacts"] > 0


def test_bench_contact_cost_needs_the_noslip_off_reference():
    from benchmarks import bench_contact_cost

    with pytest.raises(SystemExit):
        bench_contact_cost.main(["--obj", "mug", "--policy", "x.npz", "--noslip", "20", "5"])


def test_bench_grip_counts_the_servo_offsets_of_the_lifted_steps():
    import envs
    from benchmarks import bench_grip

    m = envs.make("relocate-mug").mj_model
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    B, T = 2, 10
    qpos = np.tile(m.qpos0, (B, T, 1))
    qpos[..., :30] = 0.5 * (lo + hi)  # every joint mid-range: action 0 is ctrl = q
    qpos[:, 5:, bench_grip.OBJ_Z] += 0.05  # lifted from step 5 on
    actions = np.zeros((B, T, m.nu))
    index = [a for a in range(m.nu) if m.actuator(a).name.startswith("A_FFJ")]
    thumb = [a for a in range(m.nu) if m.actuator(a).name.startswith("A_THJ")]
    # an offset of 0.2 rad on the index while lifted, and of 0.3 rad on the thumb only before
    actions[:, 5:, index] = 0.2 / (0.5 * (hi - lo))[index]
    actions[:, :5, thumb] = 0.3 / (0.5 * (hi - lo))[thumb]
    row = bench_grip.grip_table(m, qpos, actions, np.ones((B, T)), 0.02)
    assert row["lifted steps"] == row["counted steps"] == 0.5 and row["episodes lifting"] == 1.0
    assert row["index |ctrl-q|"] == pytest.approx(0.2, abs=1e-6)
    assert row["thumb |ctrl-q|"] == pytest.approx(0.0, abs=1e-6) and row["middle |ctrl-q|"] == pytest.approx(0.0, abs=1e-6)
    # a dataset's hold, not its lift, picks the steps: the thumb's offset counts there
    held = np.zeros((B, T))
    held[:, :5] = 1.0
    row = bench_grip.grip_table(m, qpos, actions, np.ones((B, T)), 0.02, held)
    assert row["counted steps"] == 0.5 and row["thumb |ctrl-q|"] == pytest.approx(0.3, abs=1e-6)
    assert row["index |ctrl-q|"] == pytest.approx(0.0, abs=1e-6)


def test_bench_grip_rejects_a_file_that_is_no_robot_demo_dataset(tmp_path):
    from benchmarks import bench_grip

    bad = tmp_path / "bad.npz"
    np.savez(bad, qpos=np.zeros((1, 2, 37)))
    with pytest.raises(ValueError, match=r"has no \['qvel', 'actions', 'mask', 'target', 'held'\]"):
        bench_grip.main(["--env", "relocate-mug", "--demos", str(bad)])
    with pytest.raises(ValueError, match="needs a relocate env"):
        bench_grip.main(["--env", "pour", "--demos", str(bad)])


def test_bench_replay_measures_the_replay_against_its_reference():
    import envs
    import mujoco
    from benchmarks import bench_replay

    m = envs.make("relocate-mug").mj_model
    B, T, z = 4, 40, bench_replay.OBJ_ADR + 2
    ref = np.tile(m.qpos0, (B, T, 1))  # the hand at rest above the table, the mug on it
    held = np.zeros((B, T))
    held[:, 10:] = 1.0
    held[:, 9] = 0.5  # a one-step ramp
    held[2] = 0.0  # never held: left out
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    # demo 1's mug just below the thumb tip (the thumb's capsule 9.6 mm from it), the others far
    ref[1, :, bench_replay.OBJ_ADR:z + 1] = d.site_xpos[m.site("S_thtip").id] - [0.0, 0.0, 0.05]
    sim = ref.copy()
    sim[1, :, bench_replay.OBJ_ADR] += 0.01  # the replay's mug 1 cm off in x throughout
    sim[1, 30:, z] += 0.03  # and lifted 3 cm late in the replay
    angle = np.radians(30.0)  # the replay's mug 0 knocked 30 deg about x before the hold
    quat = slice(bench_replay.OBJ_ADR + 3, bench_replay.OBJ_ADR + 7)
    tilted = np.zeros(4)
    mujoco.mju_mulQuat(tilted, np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0]), m.qpos0[quat])
    sim[0, 5:, quat] = tilted
    # over steps 2-4 the replay's mug 3 inside the palm: its first touch, 8 steps before the hold
    sim[3, 2:5, bench_replay.OBJ_ADR:z + 1] = d.geom_xpos[m.geom("C_palm0").id]
    # the reference's mug 3 inside the palm over steps 6-7: the reference touches 4 steps before the hold
    ref[3, 6:8, bench_replay.OBJ_ADR:z + 1] = d.geom_xpos[m.geom("C_palm0").id]
    sim[0, 10:, 6:30] += 0.01  # the replay's fingers of demo 0 0.01 rad off over the hold...
    sim[0, 9, 6:30] += 0.02  # ...and 0.02 in the ramp
    rows = bench_replay.inspect_demos(m, ref, sim, np.ones((B, T)), held, offset=5)
    assert [r["demo"] for r in rows] == [0, 1, 3]
    tipped, lifted, touched = rows
    assert touched["first touch (steps before hold)"] == 8 and touched["palm first (%)"] == 100
    assert tipped["outcome"] == "tipped" and tipped["tilt at hold (deg)"] == pytest.approx(30.0, abs=1e-3)
    assert lifted["outcome"] == "lifted" and lifted["tilt at hold (deg)"] == pytest.approx(0.0, abs=1e-3)
    assert lifted["obj shift (mm)"] == pytest.approx(10.0, abs=1e-3)
    assert lifted["obj moved (mm)"] == pytest.approx(0.0, abs=1e-6)  # off from the start, not pushed
    assert lifted["palm err world (mm)"] == pytest.approx(0.0, abs=1e-6)  # the same hand...
    assert lifted["palm err obj frame (mm)"] == pytest.approx(10.0, abs=1e-3)  # ...off the moved mug
    assert lifted["hand contacts"] == 0 and lifted["finger rmse (deg)"] == 0.0
    assert lifted["first touch (steps before hold)"] == 0 and lifted["palm first (%)"] == 0  # never touched
    assert 5.0 < lifted["thumb gap ref (mm)"] < 15.0 and lifted["thumb gap replay (mm)"] != lifted["thumb gap ref (mm)"]
    assert tipped["3-tip gap ref (mm)"] == pytest.approx(50.0) == tipped["thumb gap ref (mm)"]  # far: the reach
    assert tipped["finger rmse hold (deg)"] == pytest.approx(np.degrees(0.01), rel=1e-4)
    assert lifted["finger rmse hold (deg)"] == 0.0
    assert touched["ref first touch (steps before hold)"] == 4 and touched["ref deepest before ramp (mm)"] > 5.0
    assert lifted["ref first touch (steps before hold)"] == 0 and lifted["ref deepest before ramp (mm)"] == 0.0
    phases = bench_replay.finger_error_by_phase(ref, sim, np.ones((B, T)), held)
    assert [p["steps"] for p in phases.values()] == [67, 3, 90]  # demo 2 all before; 9 + 1 + 30 each
    assert phases["hold"]["share (%)"] == pytest.approx(100 * 30 / 34, rel=1e-4)  # 30 steps of 0.01^2, 1 of 0.02^2
    assert phases["ramp"]["rmse (deg)"] == pytest.approx(np.degrees(np.sqrt(4e-4 / 3)), rel=1e-4)
    assert phases["before the ramp"]["share (%)"] == 0.0
    table = bench_replay.summarize(rows)
    assert list(table) == ["lifted", "tipped", "all"] and table["all"]["demos"] == 3
    assert table["lifted"]["demos"] == 2  # the touched mug 3 was also lifted (into the palm)
    assert table["tipped"]["obj shift (mm)"] == tipped["obj shift (mm)"]
    assert table["lifted"]["palm first (%)"] == 50.0
    with pytest.raises(ValueError, match="shapes disagree"):
        bench_replay.inspect_demos(m, ref, sim[:, :-1], np.ones((B, T)), held)


def _carry_dataset(targets: np.ndarray, shake: float, T: int = 60) -> dict:
    """Relocate-layout demo arrays: each object rests for 10 steps, then moves on a straight line
    from its start to its target over 40 steps and stays there (with ``shake`` m of jitter on
    every step once it has left its rest)."""
    from benchmarks import bench_demo_stats as bds

    n = len(targets)
    rng = np.random.default_rng(1)
    start = np.array([-0.06, 0.0, 0.03])
    s = np.clip((np.arange(T) - 10) / 40.0, 0.0, 1.0)[None, :, None]
    obj = start + s * (targets[:, None] - start)
    obj = obj + (s > 0) * shake * rng.normal(size=obj.shape)
    qpos = np.zeros((n, T, bds.OBJ_ADR + 7))
    qpos[:, :, bds.OBJ_ADR:bds.OBJ_ADR + 3] = obj
    obs = np.zeros((n, T, 39))
    obs[:, :, 30:33] = 0.05  # palm - obj constant: the palm carries the object rigidly
    held = np.broadcast_to((s[..., 0] > 0).astype(float), (n, T))
    return {"qpos": qpos, "observations": obs, "actions": np.full((n, T, 30), 0.5),
            "rewards": np.ones((n, T)), "mask": np.ones((n, T)), "held": held, "target": targets}


def test_bench_demo_stats_measures_the_carry():
    from benchmarks import bench_demo_stats as bds

    rng = np.random.default_rng(0)
    targets = rng.uniform([-0.3, -0.15, 0.15], [0.1, 0.15, 0.25], (8, 3))
    smooth = bds.demo_stats(_carry_dataset(targets, 0.0))
    shaky = bds.demo_stats(_carry_dataset(targets, 0.003))
    straight = np.linalg.norm(targets - [-0.06, 0.0, 0.03], axis=-1)
    assert smooth["demos"] == 8 and smooth["return"] == 60.0 and smooth["final dist (m)"] < 1e-9
    assert smooth["slope x"] == pytest.approx(1.0) and smooth["slope y"] == pytest.approx(1.0)
    assert smooth["in-hand step (mm)"] == 0.0 and smooth["arm action"] == 0.5
    # the lifted part of a straight carry is shorter than the whole line; a shaken one is longer
    assert smooth["lifted path (m)"] < straight.mean() < shaky["lifted path (m)"]
    assert shaky["peak speed (m/s)"] > smooth["peak speed (m/s)"]
    assert 10 < smooth["first lift"] < smooth["first near"] <= 50


def test_bench_demo_stats_refuses_a_file_without_the_translation_fields(tmp_path):
    from benchmarks import bench_demo_stats as bds

    path = tmp_path / "demos.npz"
    np.savez(path, observations=np.zeros((2, 5, 39)), actions=np.zeros((2, 5, 30)), mask=np.ones((2, 5)))
    with pytest.raises(ValueError, match=r"has no \['qpos', 'rewards', 'held', 'target'\]"):
        bds.load(str(path))
