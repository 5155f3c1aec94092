"""Experiment entry points: config resolution for every object x algorithm, one smoke run per
algorithm (demos translated once from synthetic human demos and shared), resume, evaluate."""

import json

import numpy as np
import pytest

import algos
from dexmv_jax.config import ConfigError
from envs import RELOCATE_OBJECTS
from experiments import common


@pytest.mark.parametrize("obj", RELOCATE_OBJECTS)
@pytest.mark.parametrize("algo", algos.ALGOS)
def test_config_resolves_for_every_object_and_algorithm(obj, algo):
    for preset in common.PRESETS:
        cfg = common.make_config("relocate", obj, algo, preset)
        assert cfg.train.algo == algo and cfg.env.obj == obj
        assert cfg.env.object_scale == 0.8  # the same hyperparameters for every object
    paper = common.make_config("relocate", obj, algo, "paper")
    if algo != "bc":
        assert paper.train.num_traj == 200 and paper.env.horizon == 400
    if algo == "dapg":
        assert (paper.train.dapg.lambda0, paper.train.dapg.lambda1) == (0.1, 0.99)
        # the cpu preset's short schedule: BC start, steps in demo-normalised coordinates
        cpu = common.make_config("relocate", obj, algo, "cpu").train
        assert cpu.dapg.bc_init and cpu.trpo.normalize and not paper.train.trpo.normalize
    if algo == "soil":
        assert (paper.train.soil.lambda0, paper.train.soil.lambda1) == (0.01, 0.99)


def test_metrics_csv_widens_its_header_for_a_metric_added_on_resume(tmp_path):
    """A run resumed by a newer version logs a metric its earlier rows lack: every row still
    reads back under its own columns, the earlier ones blank (nan) in the new column."""
    common.MetricsLogger(tmp_path, 3, 10)({"iteration": np.array(0), "train/return": np.array(1.0)})
    common.MetricsLogger(tmp_path, 3, 10, start_iter=1)(
        {"iteration": np.array(1), "train/return": np.array(2.0), "value/explained_variance": np.array(0.5)})
    rows = common.read_csv(tmp_path / "metrics_train.csv")
    np.testing.assert_array_equal(rows["iteration"], [0, 1])
    np.testing.assert_array_equal(rows["train/return"], [1.0, 2.0])
    np.testing.assert_array_equal(rows["value/explained_variance"], [np.nan, 0.5])


def test_metrics_csv_of_a_resumed_run_drops_the_iterations_run_again(tmp_path):
    """A job killed after its last checkpoint (iteration 2) had logged iterations 2 and 3; the
    resumed run logs them again, so each iteration appears once, with the new values."""
    log = common.MetricsLogger(tmp_path, 4, 10)
    for it in range(4):
        log({"iteration": np.array(it), "train/return": np.array(float(it))})
    log({"iteration": np.array(1), "eval/return": np.array(5.0)})
    log({"iteration": np.array(3), "eval/return": np.array(7.0)})
    resumed = common.MetricsLogger(tmp_path, 4, 10, start_iter=2)
    for it in (2, 3):
        resumed({"iteration": np.array(it), "train/return": np.array(10.0 + it)})
    rows = common.read_csv(tmp_path / "metrics_train.csv")
    np.testing.assert_array_equal(rows["iteration"], [0, 1, 2, 3])
    np.testing.assert_array_equal(rows["train/return"], [0.0, 1.0, 12.0, 13.0])
    np.testing.assert_array_equal(common.read_csv(tmp_path / "metrics_eval.csv")["iteration"], [1])


def test_pour_presets_drop_noslip_except_paper():
    for preset, want in (("cpu", 0), ("smoke", 0), ("paper", None)):
        assert common.make_config("pour", None, "dapg", preset).env.physics.noslip_iterations == want
    assert common.make_config("place_inside", None, "dapg", "cpu").env.physics.noslip_iterations is None


def test_overrides_and_bad_keys():
    cfg = common.make_config("relocate", "mug", "dapg", "cpu",
                             ["train.num_iters=70", "env.object_scale=0.9", "run.seeds=(0,1,2)"])
    assert cfg.train.num_iters == 70 and cfg.env.object_scale == 0.9 and cfg.run.seeds == (0, 1, 2)
    with pytest.raises(ConfigError, match="num_iters"):
        common.make_config("relocate", "mug", "dapg", "cpu", ["train.num_iter=7"])
    with pytest.raises(ConfigError, match="preset"):
        common.make_config("relocate", "mug", "dapg", "fast")
    # A schedule whose checkpoint chunks split an evaluation block fails before anything compiles.
    with pytest.raises(ConfigError, match="chunk_iters .10. must be a positive multiple of train.eval_every .4."):
        common.make_config("relocate", "mug", "bc", "cpu", ["train.eval_every=4"])
    with pytest.raises(ConfigError, match="train.num_iters .25. must be a multiple of eval_every .10."):
        common.make_config("relocate", "mug", "dapg", "cpu", ["train.num_iters=25"])


def test_demos_limit_keeps_the_first_demos_and_refuses_more_than_there_are():
    from algos.demos import Demos
    from experiments import runner

    n, t = 5, 3
    demos = Demos(observations=np.arange(n * t * 2, dtype=float).reshape(n, t, 2),
                  actions=np.ones((n, t, 1)), mask=np.ones((n, t)), rewards=np.zeros((n, t)))
    first = runner.limit_demos(demos, 2, "d.npz")
    assert first.num_demos == 2 and first.rewards.shape == (2, t) and first.qpos is None
    np.testing.assert_array_equal(first.observations, demos.observations[:2])
    assert runner.limit_demos(demos, 0) is demos
    with pytest.raises(ValueError, match=r"demos.limit=6 but the demos from d.npz hold only 5"):
        runner.limit_demos(demos, 6, "d.npz")
    cfg = common.make_config("relocate", "mug", "dapg", "cpu", ["demos.limit=40"])
    assert cfg.demos.limit == 40 and runner.demo_label(cfg) == "synthetic (first 40)"
    with pytest.raises((ValueError, ConfigError), match="demos.limit must be >= 0"):
        common.make_config("relocate", "mug", "dapg", "cpu", ["demos.limit=-1"])


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    """Synthetic human demos translated once for every smoke run (the default demo route)."""
    from experiments import translate

    path = tmp_path_factory.mktemp("demos") / "mug_demos.npz"
    dataset, summary = translate.translate("relocate", "mug", "synthetic", num=4, seed=0)
    translate.save_dataset(path, dataset)
    assert summary["num_demos"] == 4
    assert np.isfinite(dataset["observations"]).all() and np.abs(dataset["actions"]).max() <= 1.0
    return path


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("algo", algos.ALGOS)
def test_smoke_run_per_algorithm(algo, demo_file, tmp_path, capsys):
    from experiments import evaluate, relocate

    args = ["--obj", "mug", "--algo", algo, "--preset", "smoke", "--out", str(tmp_path),
            "--demos", str(demo_file), "run.video=false"]
    summary = relocate.main(args)
    out = capsys.readouterr().out
    run = tmp_path / f"relocate-mug-{algo}-smoke"
    assert "iter" in out and "eval" in out  # progress while it runs
    for name in ("config.json", "metrics_train.csv", "metrics_eval.csv", "checkpoint.npz",
                 "eval.json", "results.md", "learning_curve.png", "policy.npz"):
        assert (run / name).exists(), name
    ev = json.loads((run / "eval.json").read_text())
    assert 0.0 <= ev["success_mean"] <= 1.0 and ev["iterations"] == 2
    assert summary["success_mean"] == ev["success_mean"]
    # Rerunning the same command resumes: nothing left to train, the same policy evaluates.
    again = relocate.main(args)
    assert again["iterations"] == 2
    assert again["success_per_seed"] == ev["success_per_seed"]
    # The same run under another setting is refused, naming it, and its config.json is kept.
    saved = (run / "config.json").read_text()
    with pytest.raises(ValueError, match=r"train.eval_episodes: 2 in the checkpoint, 3 now"):
        relocate.main(args + ["train.eval_episodes=3"])
    assert (run / "config.json").read_text() == saved
    # The saved policy re-evaluates; the last line is what scripts read.
    capsys.readouterr()
    evaluate.main([str(run), "--episodes", "2"])
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("success=")
    # The checkpoint holds the same (first-seed) policy as policy.npz.
    evaluate.main([str(run / "checkpoint.npz"), "--episodes", "2"])
    assert capsys.readouterr().out.strip().splitlines()[-1] == last


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("task", ["pour", "place_inside"])
def test_pour_and_place_smoke_runs(task, tmp_path):
    import importlib

    cli = importlib.import_module(f"experiments.{task}")
    summary = cli.main(["--algo", "trpo", "--preset", "smoke", "--out", str(tmp_path), "run.video=false"])
    assert summary["env"] == task and summary["iterations"] == 2
    # the run's table reports the task score in %, as the paper's pour / place-inside tables do
    score = summary["metrics_per_seed"]["score"]
    assert len(score) == 1 and 0.0 <= score[0] <= 1.0
    results = (tmp_path / f"{task}-trpo-smoke" / "results.md").read_text()
    assert "| RL (TRPO) |" in results and "task score (%)" in results
    assert f"{100 * score[0]:.1f}±0.0 (1)" in results
    assert "score" in summary["metrics"] and 0.0 <= summary["metrics"]["score"] <= 1.0
    if task == "place_inside":  # demo-based algorithms translate the task's synthetic demos
        summary = cli.main(["--algo", "dapg", "--preset", "smoke", "--out", str(tmp_path), "run.video=false",
                            "demos.num=2"])
        assert summary["iterations"] == 2 and np.isfinite(summary["metrics"]["score"])
        demos = np.load(tmp_path / "place_inside-dapg-smoke" / "demos.npz")
        assert demos["actions"].shape[:2] == (2, 50) and str(demos["task"]) == "place_inside"


def test_sweep_aggregates_the_papers_tables(tmp_path):
    from experiments import sweep

    def write(name, success, score=None):
        ev = {"env": name, "success_per_seed": success}
        if score is not None:
            ev["metrics_per_seed"] = {"score": score}
        (tmp_path / name).mkdir()
        (tmp_path / name / "eval.json").write_text(json.dumps(ev))

    write("relocate-mug-dapg-cpu", [1.0, 0.5])
    write("relocate-tomato_soup_can-trpo-cpu", [0.25])
    table = sweep.main(["--objs", "mug", "tomato_soup_can", "--algos", "dapg", "trpo",
                        "--aggregate-only", "--out", str(tmp_path)])
    assert "| DAPG | 0.75±0.25 (2) | - |" in table and "| RL (TRPO) | - | 0.25±0.00 (1) |" in table
    assert (tmp_path / "sweep-relocate-cpu.md").read_text().strip() == table
    # seeds trained later under another run name join their cell
    extra = {"env": "relocate-mug", "algo": "dapg", "preset": "cpu", "seeds": [2], "success_per_seed": [0.0]}
    (tmp_path / "mug-seed2").mkdir()
    (tmp_path / "mug-seed2" / "eval.json").write_text(json.dumps(extra))
    table = sweep.main(["--objs", "mug", "tomato_soup_can", "--algos", "dapg", "trpo", "--aggregate-only",
                        "--out", str(tmp_path), "--runs", str(tmp_path / "mug-seed2")])
    assert "| DAPG | 0.50±0.41 (3) | - |" in table
    (tmp_path / "mug-seed0").mkdir()
    (tmp_path / "mug-seed0" / "eval.json").write_text(json.dumps({**extra, "seeds": [0]}))
    with pytest.raises(ValueError, match="seed 0 of mug dapg is in two runs"):
        sweep.main(["--objs", "mug", "--algos", "dapg", "--aggregate-only", "--out", str(tmp_path),
                    "--runs", str(tmp_path / "mug-seed0")])
    with pytest.raises(ValueError, match=r"already holds seeds \[2\] of mug dapg"):  # before any training
        sweep.main(["--objs", "mug", "--algos", "dapg", "--seeds", "2", "--out", str(tmp_path),
                    "--runs", str(tmp_path / "mug-seed2")])
    with pytest.raises(ValueError, match="not a cell of this table"):
        sweep.main(["--objs", "mug", "--algos", "trpo", "--aggregate-only", "--out", str(tmp_path),
                    "--runs", str(tmp_path / "mug-seed2")])
    with pytest.raises(ValueError, match="is a 'cpu' run; this table is preset 'smoke'"):
        sweep.main(["--objs", "mug", "--algos", "dapg", "--aggregate-only", "--out", str(tmp_path),
                    "--preset", "smoke", "--runs", str(tmp_path / "mug-seed2")])
    # the table from evaluation JSON files alone (as RESULTS.md rebuilds it from results/)
    (tmp_path / "mug-seed0" / "eval.json").rename(tmp_path / "eval_seed0.json")
    table = sweep.main(["--objs", "mug", "--algos", "dapg", "--out", str(tmp_path), "--only-runs",
                        "--runs", str(tmp_path / "eval_seed0.json"), str(tmp_path / "mug-seed2" / "eval.json")])
    assert "| DAPG | 0.00±0.00 (2) |" in table
    (tmp_path / "eval_long.json").write_text(json.dumps({**extra, "seeds": [3], "iterations": 450}))
    with pytest.raises(ValueError, match="trained 450 iterations; this table's 'cpu' schedule is 300"):
        sweep.main(["--objs", "mug", "--algos", "dapg", "--only-runs", "--runs", str(tmp_path / "eval_long.json")])
    table = sweep.main(["--objs", "mug", "--algos", "dapg", "--out", str(tmp_path), "--only-runs",
                        "--runs", str(tmp_path / "eval_long.json"), "--", "train.num_iters=450"])
    assert "| DAPG | 0.00±0.00 (1) |" in table
    with pytest.raises(FileNotFoundError, match="override after --runs is read as a run"):
        sweep.main(["--objs", "mug", "--algos", "dapg", "--only-runs", "--runs", str(tmp_path / "eval_long.json"),
                    "train.num_iters=450"])
    # pour and place inside report the mean task score in %, as the paper does
    write("pour-dapg-cpu", [0.0, 1.0], score=[0.2, 0.3])
    write("place_inside-dapg-cpu", [0.0], score=[0.125])
    write("place_inside-soil-cpu", [1.0])  # written before per-seed scores were recorded
    with pytest.raises(KeyError, match="rerun the run's command"):
        sweep.main(["--task", "pour_place", "--algos", "soil", "dapg", "--aggregate-only",
                    "--out", str(tmp_path)])
    table = sweep.main(["--task", "pour_place", "--algos", "dapg", "--aggregate-only", "--out", str(tmp_path)])
    assert "| Model | pour | place_inside |" in table
    assert "| DAPG | 25.0±5.0 (2) | 12.5±0.0 (1) |" in table and "task score (%)" in table
