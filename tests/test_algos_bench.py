"""The training-throughput benchmark runs end to end on the toy env and prints its table."""

from __future__ import annotations

import json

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
