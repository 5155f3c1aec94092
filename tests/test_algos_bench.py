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
        assert r["env_steps_per_s"] > 0 and r["physics_steps_per_s"] >= r["env_steps_per_s"]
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
