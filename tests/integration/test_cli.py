"""The command line end to end on tiny settings: generate, train, resume, evaluate, reproduce."""

import json
import warnings

import numpy as np
import pytest
from click.testing import CliRunner

from hypermpc.cli import main


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


@pytest.fixture(scope="module")
def data_dir(pendulum_data):
    return pendulum_data


def test_generate_appends_bang_bang_episodes(runner, tmp_path):
    from hypermpc.data import load_dataset
    from hypermpc.models import PENDULUM

    out = tmp_path / "mixed"
    result = runner.invoke(main, ["generate", "pendulum", "--out", str(out), "--episodes", "2",
                                  "--bang-bang-episodes", "1", "--seed", "1"])
    assert result.exit_code == 0 and "wrote 3 episodes" in result.output, result.output
    assert list(load_dataset(out, PENDULUM).ids) == ["episode_0", "episode_1", "bang_bang_0"]


@pytest.mark.parametrize("command", ["generate", "train", "evaluate", "reproduce", "control"])
def test_every_command_has_help(runner, command):
    result = runner.invoke(main, [command, "--help"])
    assert result.exit_code == 0
    assert "--out" in result.output or "--data" in result.output


def test_train_resume_and_evaluate(runner, data_dir, tmp_path):
    const = tmp_path / "const_l"
    result = runner.invoke(main, ["train", "pendulum", "--model", "const_l", "--data",
                                  str(data_dir), "--out", str(const), "--preset", "tiny"])
    assert result.exit_code == 0, result.output
    assert {"best.eqx", "config.json", "history.json", "resume.eqx"} <= {
        p.name for p in const.iterdir()}
    config = json.loads((const / "config.json").read_text())
    assert config["normaliser"]["state_scale"][1] > 1.0  # dq scaled by the training max
    assert config["schema"]["states"] == {"q": "q", "dq": "dq"}

    hyper = tmp_path / "hyperpm"
    result = runner.invoke(main, ["train", "pendulum", "--model", "hyperpm", "--data",
                                  str(data_dir), "--out", str(hyper), "--preset", "tiny",
                                  "--init", str(const)])
    assert result.exit_code == 0, result.output
    assert json.loads((hyper / "config.json").read_text())["init_run"] == str(const)

    result = runner.invoke(main, ["train", "pendulum", "--model", "const_l", "--data",
                                  str(data_dir), "--out", str(const), "--preset", "tiny",
                                  "--epochs", "3", "--resume"])
    assert result.exit_code == 0, result.output
    history = json.loads((const / "history.json").read_text())["history"]
    assert [h["epoch"] for h in history] == [0, 1, 2]

    result = runner.invoke(main, ["evaluate", "--data", str(data_dir), str(const), str(hyper),
                                  "--json", str(tmp_path / "pred.json")])
    assert result.exit_code == 0, result.output
    assert "`const_l`" in result.output and "`hyperpm`" in result.output
    pred = json.loads((tmp_path / "pred.json").read_text())
    assert set(pred) == {"const_l", "hyperpm"}
    assert pred["const_l"]["n_windows"] > 0 and pred["const_l"]["error_mean"] > 0


def test_bad_data_gives_a_clear_error(runner, tmp_path):
    (tmp_path / "schema.json").write_text(json.dumps({
        "model": "pendulum", "sample_time": 0.01, "states": {"q": "q", "dq": "dq"},
        "controls": {"tau": "tau"}, "files": ["missing*.csv"]}))
    result = runner.invoke(main, ["train", "pendulum", "--model", "const_l", "--data",
                                  str(tmp_path), "--out", str(tmp_path / "run"),
                                  "--preset", "tiny"])
    assert result.exit_code == 2
    assert "missing*.csv" in result.output


def test_evaluate_rejects_a_directory_that_is_not_a_run(runner, data_dir, tmp_path):
    result = runner.invoke(main, ["evaluate", "--data", str(data_dir), str(tmp_path)])
    assert result.exit_code == 2
    assert "config.json" in result.output and "hypermpc train" in result.output



def test_control_runs_a_trained_predictor_in_closed_loop(runner, data_dir, tmp_path):
    run = tmp_path / "const_l"
    result = runner.invoke(main, ["train", "pendulum", "--model", "const_l", "--data",
                                  str(data_dir), "--out", str(run), "--preset", "tiny"])
    assert result.exit_code == 0, result.output
    out = tmp_path / "ctl"
    result = runner.invoke(main, ["control", "pendulum", "--model", str(run), "--out",
                                  str(out), "--episodes", "2", "--seconds", "0.2",
                                  "--nodes", "20", "--terminal-scale", "350",
                                  "--hard-torque-bound", "--qp-accept-tol", "0",
                                  "--rti-iterations", "2", "--qp-cond-n", "5"])
    assert result.exit_code == 0, result.output
    report = json.loads((out / "control.json").read_text())
    assert report["controller"] == "const_l" and len(report["episodes"]) == 2
    assert report["settings"]["terminal_scale"] == 350
    assert report["settings"]["soft_torque"] is None
    assert report["settings"]["qp_accept_tol"] == 0
    assert report["settings"]["rti_iterations"] == 2
    assert report["settings"]["qp_cond_n"] == 5
    assert report["mpc"]["const_l"]["n_episodes"] == 2
    assert (out / "figures" / "mpc_swingup.png").exists()
    result = runner.invoke(main, ["control", "pendulum", "--model", str(tmp_path), "--out",
                                  str(out)])
    assert result.exit_code == 2 and "config.json" in result.output


def test_every_system_is_registered_whatever_was_imported_first():
    # Regression: importing one system's module directly used to hide the others.
    import subprocess
    import sys

    code = ("import hypermpc.systems.pendulum.system\n"
            "from hypermpc.experiment import get_system\n"
            "print(get_system('f1tenth').model.name, get_system('pendulum').model.name)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["single_track", "pendulum"]


@pytest.mark.parametrize("args, message", [
    (["train", "nosuch", "--model", "const_l", "--data", ".", "--out", "x"],
     "unknown system 'nosuch'"),
    (["train", "pendulum", "--model", "nosuch", "--data", ".", "--out", "x"],
     "'nosuch' is not one of"),
    (["train", "pendulum", "--model", "const_l", "--preset", "huge", "--data", ".",
      "--out", "x"], "'huge' is not one of"),
    (["reproduce", "pendulum", "--preset", "nosuch", "--out", "x"], "'nosuch' is not one of"),
    (["train", "no_file.py:CART", "--model", "const_l", "--data", ".", "--out", "x"],
     "no such file"),
])
def test_unknown_names_are_usage_errors_that_list_the_choices(runner, args, message):
    result = runner.invoke(main, args)
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output


def test_system_specific_options_and_choices_appear_in_help(runner):
    result = runner.invoke(main, ["control", "pendulum", "--help"])
    assert result.exit_code == 0
    assert "--hard-torque-bound" in result.output and "--nodes" in result.output
    result = runner.invoke(main, ["train", "f1tenth", "--help"])
    assert "hyperpm_sigma0.05" in result.output  # ablation variants are choices too
    result = runner.invoke(main, ["generate", "pendulum", "--help"])
    assert "--bang-bang-episodes" in result.output
    result = runner.invoke(main, ["generate", "f1tenth", "--out", "x"])
    assert result.exit_code == 2 and "no simulator" in result.output
    result = runner.invoke(main, ["systems"])
    assert "pendulum" in result.output and "task swingup" in result.output


def test_run_errors_name_the_problem(runner, data_dir, tmp_path, f1tenth_csv):
    const = tmp_path / "const_l"
    assert runner.invoke(main, ["train", "pendulum", "--model", "const_l", "--data",
                                str(data_dir), "--out", str(const), "--preset",
                                "tiny"]).exit_code == 0
    car = tmp_path / "car"
    result = runner.invoke(main, ["train", "f1tenth", "--model", "const_l", "--data",
                                  str(f1tenth_csv), "--out", str(car), "--preset", "tiny"])
    assert result.exit_code == 0, result.output
    # --init from a run of another model
    result = runner.invoke(main, ["train", "f1tenth", "--model", "hyperpm", "--data",
                                  str(f1tenth_csv), "--out", str(tmp_path / "h"), "--preset",
                                  "tiny", "--init", str(const)])
    assert result.exit_code == 2 and "model 'pendulum', not 'single_track'" in result.output
    # evaluating runs of two systems together
    result = runner.invoke(main, ["evaluate", "--data", str(data_dir), str(const), str(car)])
    assert result.exit_code == 2 and "different systems" in result.output
    # a run of another system in control
    result = runner.invoke(main, ["control", "pendulum", "--model", str(car), "--out",
                                  str(tmp_path / "ctl")])
    assert result.exit_code == 2 and "run of the 'f1tenth' system" in result.output
    assert not (tmp_path / "ctl" / "control.json").exists()
    # training into an existing run without --resume/--overwrite keeps it
    before = (const / "best.eqx").read_bytes()
    result = runner.invoke(main, ["train", "pendulum", "--model", "const_s", "--data",
                                  str(data_dir), "--out", str(const), "--preset", "tiny"])
    assert result.exit_code == 2 and "--overwrite" in result.output
    assert (const / "best.eqx").read_bytes() == before
    # --resume with another model says what differs
    result = runner.invoke(main, ["train", "pendulum", "--model", "const_s", "--data",
                                  str(data_dir), "--out", str(const), "--preset", "tiny",
                                  "--resume"])
    assert result.exit_code == 2 and "predictor.name: 'const_l' → 'const_s'" in result.output
    for args in (["evaluate", "--data", str(data_dir), str(tmp_path)],
                 ["control", "pendulum", "--model", str(tmp_path), "--out", str(tmp_path / "c")]):
        result = runner.invoke(main, args)
        assert result.exit_code == 2 and "config.json" in result.output


def test_divergence_exits_with_3_and_keeps_the_run(runner, tmp_path):
    from hypermpc.data import DataWarning, load_dataset, save_dataset
    from hypermpc.models import PENDULUM
    from hypermpc.systems.pendulum.data import generate_pendulum_data

    clean = generate_pendulum_data(tmp_path / "clean", 12, seed=2, episode_s=1.0)
    data = load_dataset(clean, PENDULUM)
    episodes = list(data)
    for episode in episodes:  # an absurd velocity in every episode: the rollouts overflow
        episode.states[50, 1] = 1e30
    save_dataset(tmp_path / "bad", episodes, data.schema)
    with warnings.catch_warnings():
        warnings.simplefilter("always", DataWarning)  # the suite turns warnings into errors
        result = runner.invoke(main, ["train", "pendulum", "--model", "const_l", "--data",
                                      str(tmp_path / "bad"), "--out", str(tmp_path / "run"),
                                      "--preset", "tiny"])
    assert result.exit_code == 3, result.output
    assert "warning: " in result.output and "column 'dq'" in result.output
    assert "diverged" in result.output and "--lr" not in result.output
    assert json.loads((tmp_path / "run" / "history.json").read_text())["status"] == "diverged"
    # --strict rejects the log before any training, naming the column
    result = runner.invoke(main, ["--strict", "train", "pendulum", "--model", "const_l",
                                  "--data", str(tmp_path / "bad"), "--out",
                                  str(tmp_path / "strict"), "--preset", "tiny"])
    assert result.exit_code == 2 and "'dq'" in result.output, result.output
    assert not (tmp_path / "strict" / "config.json").exists()


def test_generate_racing_writes_the_plants_laps_in_the_logs_columns(runner, tmp_path):
    pytest.importorskip("slipx")
    from hypermpc.data import load_dataset
    from hypermpc.models.car import SINGLE_TRACK

    out = tmp_path / "racing"
    result = runner.invoke(main, ["generate", "racing", "--out", str(out), "--episodes", "2",
                                  "--episode-seconds", "2"])
    assert result.exit_code == 0, result.output
    dataset = load_dataset(out, SINGLE_TRACK)
    assert len(dataset.episodes) == 2 and all(135 <= len(ep) <= 200 for ep in dataset.episodes)
    assert {"fz_fl", "transfer_long", "s", "n"} <= set(dataset.episodes[0].extras)


def test_generate_racing_drives_a_users_track_and_names_a_bad_one(runner, tmp_path):
    pytest.importorskip("slipx")
    from conftest import write_circle_track

    from hypermpc.data import load_dataset
    from hypermpc.models.car import SINGLE_TRACK

    ring = write_circle_track(tmp_path / "ring.csv", radius=3.0, width=0.5)
    out = tmp_path / "racing"
    result = runner.invoke(main, ["generate", "racing", "--out", str(out), "--episodes", "1",
                                  "--episode-seconds", "2", "--track", str(ring)])
    assert result.exit_code == 0, result.output
    episode = load_dataset(out, SINGLE_TRACK)[0]
    radius = np.hypot(episode.extras["x"], episode.extras["y"])
    assert np.all(np.abs(radius - 3.0) < 0.5 + 0.3)  # on the ring, within its widths
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    result = runner.invoke(main, ["generate", "racing", "--out", str(tmp_path / "b"),
                                  "--episodes", "1", "--track", str(bad)])
    assert result.exit_code == 2 and str(bad) in result.output
    assert "Traceback" not in result.output and not (tmp_path / "b").exists()
