"""The fault cases a user met (implausible data, a user's broken model, confusing messages,
held-out splits): each gives the right result or one line naming the thing and the fix,
leaves nothing behind, and changes nothing that existed before."""

import errno
import json
import os
import textwrap

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from hypermpc.cli import main
from hypermpc.data import load_dataset
from hypermpc.models import PENDULUM


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


@pytest.fixture(scope="module")
def const(runner, pendulum_data, tmp_path_factory):
    run = tmp_path_factory.mktemp("faults") / "const_l"
    _ok(_train(runner, pendulum_data, run))
    return run


def _train(runner, data, out, *extra, model="const_l", system="pendulum"):
    return runner.invoke(main, ["train", system, "--model", model, "--data", str(data),
                                "--out", str(out), "--preset", "tiny", *extra])


def _ok(result):
    assert result.exit_code == 0, result.output
    return result


def _one_line_error(result, *words, code=2):
    assert result.exit_code == code, result.output
    assert isinstance(result.exception, SystemExit), result.exception  # not a traceback
    for word in words:
        assert word in result.output, result.output
    return result


def _copy_dataset(src, dst, change=None, schema_change=None):
    """The 12 shared episodes, optionally changed, as a new dataset folder."""
    dst.mkdir(parents=True)
    frame = pd.read_parquet(src / "episodes.parquet")
    if change is not None:
        frame = change(frame)
    frame.to_parquet(dst / "episodes.parquet")
    schema = json.loads((src / "schema.json").read_text())
    if schema_change is not None:
        schema = schema_change(schema)
    (dst / "schema.json").write_text(json.dumps(schema))
    return dst


def _scaled(frame):
    frame = frame.copy()
    frame["q"] = frame["q"] * 1e12
    return frame


@pytest.mark.filterwarnings("always::hypermpc.data.DataWarning")  # what a user's shell shows
def test_data_scaled_by_1e12_warn_and_fail_under_strict(runner, pendulum_data, tmp_path):
    huge = _copy_dataset(pendulum_data, tmp_path / "huge", _scaled)
    result = _ok(_train(runner, huge, tmp_path / "run", "--epochs", "1"))
    assert "warning:" in result.output and "column 'q'" in result.output
    assert "wrong unit or scaled" in result.output
    strict = runner.invoke(main, ["--strict", "train", "pendulum", "--model", "const_l",
                                  "--data", str(huge), "--out", str(tmp_path / "strict"),
                                  "--preset", "tiny"])
    _one_line_error(strict, "column 'q'", "wrong unit or scaled")
    assert not (tmp_path / "strict").exists()  # a command that failed leaves nothing


def test_the_mpc_rejects_a_negative_positive_parameter():
    from hypermpc.mpc import build_solver
    from hypermpc.systems.pendulum.swingup import X_REF, SwingUp, SwingUpConfig

    task = SwingUp(SwingUpConfig(n_nodes=20))
    solver = build_solver(task.ocp(), "rti")
    theta = PENDULUM.nominal * np.array([-1.0, 1, 1, 1, 1])
    with pytest.raises(ValueError, match="parameter 'm' of model 'pendulum_mpc' is "
                                         "declared positive, got -1 at stage 0"):
        solver.solve(np.array([0.0, 0.0, 0.0]), np.tile(theta, (20, 1)), X_REF)
    zero_gear = PENDULUM.nominal * np.array([1.0, 1, 1, 1, 0])  # the oracle's free play
    plan, status = solver.solve(np.array([0.0, 0.0, 0.0]), zero_gear, X_REF)
    assert status.success and np.isfinite(plan.x).all()


USER_MODELS = textwrap.dedent('''
    from hypermpc.models import DynamicsModel, Parameter, Variable

    STATES = (Variable("q", "rad", angle=True), Variable("dq", "rad/s"))
    CONTROLS = (Variable("tau", "N m"),)
    PARAMS = (Parameter("m", "kg", 1.0, positive=True),)

    def raises(ops, x, u, theta):
        raise ValueError("boom in user dynamics")

    def shape(ops, x, u, theta):
        return ops.stack([x[1], u[0], x[0]])

    def nan(ops, x, u, theta):
        return ops.stack([x[1], ops.log(-theta[0]) + u[0]])

    RAISES = DynamicsModel("um_raises", STATES, CONTROLS, PARAMS, raises)
    SHAPE = DynamicsModel("um_shape", STATES, CONTROLS, PARAMS, shape)
    NANM = DynamicsModel("um_nan", STATES, CONTROLS, PARAMS, nan)
''')


@pytest.fixture(scope="module")
def user_models(tmp_path_factory):
    path = tmp_path_factory.mktemp("um") / "base.py"
    path.write_text(USER_MODELS)
    return path


def _user_data(pendulum_data, folder, model):
    return _copy_dataset(pendulum_data, folder, schema_change=lambda s: {
        **{k: v for k, v in s.items() if k not in ("extras", "units")}, "model": model})


def test_a_user_model_that_raises_names_itself_its_error_and_its_line(runner, user_models,
                                                                     pendulum_data, tmp_path):
    data = _user_data(pendulum_data, tmp_path / "data", "um_raises")
    result = _train(runner, data, tmp_path / "run", system=f"{user_models}:RAISES")
    _one_line_error(result, f"{user_models}:RAISES: the dynamics raised ValueError: boom in "
                    "user dynamics", f'File "{user_models}", line 9, in raises')
    assert not (tmp_path / "run").exists()


def test_a_user_model_of_the_wrong_shape_is_caught_when_it_is_loaded(runner, user_models,
                                                                    pendulum_data, tmp_path):
    data = _user_data(pendulum_data, tmp_path / "data", "um_shape")
    result = _train(runner, data, tmp_path / "run", system=f"{user_models}:SHAPE")
    _one_line_error(result, "the dynamics returned shape (3,), but the model has 2 states "
                    "(q, dq)")


def test_nan_dynamics_at_the_nominal_parameters_are_blamed_on_the_model(
        runner, user_models, pendulum_data, tmp_path):
    data = _user_data(pendulum_data, tmp_path / "data", "um_nan")
    result = _train(runner, data, tmp_path / "run", system=f"{user_models}:NANM")
    _one_line_error(result, "The model 'um_nan' itself gives a non-finite derivative",
                    "check the model's dynamics", code=3)
    assert "learning rate" not in result.output


def test_generating_the_same_dataset_again_says_so(runner, tmp_path):
    args = ["generate", "pendulum", "--out", str(tmp_path / "d"), "--episodes", "2",
            "--seed", "1"]
    _ok(runner.invoke(main, args))
    before = (tmp_path / "d" / "episodes.parquet").read_bytes()
    _one_line_error(runner.invoke(main, args), "already holds this dataset (generated with "
                    "the same settings")
    assert (tmp_path / "d" / "episodes.parquet").read_bytes() == before


def test_too_few_episodes_to_split_name_the_data_and_the_minimum(runner, pendulum_data,
                                                                tmp_path):
    one = _copy_dataset(pendulum_data, tmp_path / "one",
                        lambda f: f[f["episode"] == f["episode"].iloc[0]])
    _one_line_error(_train(runner, one, tmp_path / "run"), f"{one}: 1 episode(s) are too few",
                    "at least 5 episodes", "--split")
    assert not (tmp_path / "run").exists()


def test_an_f1tenth_run_on_a_pendulum_dataset_names_both(runner, pendulum_data, tmp_path,
                                                        f1tenth_csv):
    run = tmp_path / "f1_cl"
    _ok(runner.invoke(main, ["train", "f1tenth", "--model", "const_l", "--data",
                             str(f1tenth_csv), "--out", str(run), "--preset", "tiny",
                             "--epochs", "1"]))
    _one_line_error(runner.invoke(main, ["evaluate", "--data", str(pendulum_data), str(run)]),
                    f"{run} is a f1tenth run", "the F1TENTH log CSV", "is a folder")


def test_a_wrong_state_name_in_the_schema_is_pointed_at(runner, pendulum_data, tmp_path):
    def rename(schema):
        schema["states"] = {"q": "q", "speed": "dq"}
        return schema

    bad = _copy_dataset(pendulum_data, tmp_path / "bad", schema_change=rename)
    _one_line_error(_train(runner, bad, tmp_path / "run"),
                    "'dq' is the column of the state named 'speed'",
                    "is 'speed' meant to be 'dq'?")


def test_a_broken_symbolic_link_is_named_as_one(runner, pendulum_data, tmp_path):
    folder = _copy_dataset(pendulum_data, tmp_path / "linked",
                           schema_change=lambda s: {**s, "files": ["link.parquet"]})
    (folder / "link.parquet").symlink_to(tmp_path / "nonexistent.parquet")
    _one_line_error(_train(runner, folder, tmp_path / "run"),
                    "'link.parquet' in 'files' is a broken symbolic link")


def test_fine_nodes_beyond_the_coarse_grid_name_both_options(runner, const, tmp_path):
    result = runner.invoke(main, ["control", "pendulum", "--model", str(const), "--out",
                                  str(tmp_path / "ctl"), "--preset", "tiny", "--episodes", "1",
                                  "--coarse-nodes", "5", "--fine-nodes", "50"])
    _one_line_error(result, "--fine-nodes 50 must be less than --coarse-nodes 5")
    assert not (tmp_path / "ctl").exists()
    # the options are checked together, not each against the other's default
    fine = runner.invoke(main, ["control", "pendulum", "--model", str(const), "--out",
                                str(tmp_path / "ok"), "--preset", "tiny", "--episodes", "1",
                                "--seconds", "0.05", "--coarse-nodes", "10", "--fine-nodes",
                                "4"])
    _ok(fine)


@pytest.mark.parametrize("address, words", [
    ("nohost:xx", "not HOST:PORT"),
    ("127.0.0.1:1", "nothing answers there"),
])
def test_a_bad_ray_address_is_a_short_error(runner, tmp_path, address, words):
    pytest.importorskip("ray")
    result = runner.invoke(main, ["reproduce", "pendulum", "--preset", "tiny", "--out",
                                  str(tmp_path / "r"), "--executor", "ray", "--address",
                                  address])
    _one_line_error(result, f"--address {address}: {words}")
    assert "token" not in result.output.lower() and len(result.output) < 300


def test_a_full_disk_names_the_file_and_the_fix(runner, pendulum_data, tmp_path, monkeypatch):
    import hypermpc._io as io

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(io.os, "replace", full)
    result = _train(runner, pendulum_data, tmp_path / "run")
    _one_line_error(result, "config.json: No space left on device",
                    "free some space or choose another --out")


def test_a_sweep_whose_every_job_fails_reports_them_and_exits_4(runner, pendulum_data,
                                                               tmp_path):
    other = tmp_path / "f1_init"
    other.mkdir()
    (other / "config.json").write_text("{}")  # not a run: every value's job fails
    result = runner.invoke(main, ["sweep", "pendulum", "--model", "hyperpm", "--set",
                                  "gru_size=4,8", "--out", str(tmp_path / "sw"), "--data",
                                  str(pendulum_data), "--preset", "tiny", "--init", str(other),
                                  "--workers", "1"])
    _one_line_error(result, "these jobs failed", "train:gru_size=4", code=4)
    report = (tmp_path / "sw" / "sweep.md").read_text()
    assert "Failed jobs" in report and "gru_size=8" in report
    payload = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert payload["runs"] == {} and set(payload["failed_jobs"]) == {"train:gru_size=4",
                                                                     "train:gru_size=8"}


def test_reproduce_passes_workers_to_its_pool(runner, tmp_path, monkeypatch):
    import hypermpc.experiment as experiment

    captured = {}

    def fake_reproduce(system, preset, out, **kwargs):
        captured.update(kwargs)
        return {"prediction": {}, "timing": {"total_s": 0.0}}

    monkeypatch.setattr(experiment, "reproduce", fake_reproduce)
    _ok(runner.invoke(main, ["reproduce", "pendulum", "--preset", "tiny", "--out",
                             str(tmp_path / "r"), "--workers", "1"]))
    assert captured["workers"] == 1


def _split_file(path, dataset_ids, train, val, test):
    path.write_text(json.dumps({"train": [dataset_ids[i] for i in train],
                                "val": [dataset_ids[i] for i in val],
                                "test": [dataset_ids[i] for i in test]}))
    return path


def test_a_split_file_trains_and_evaluates_exactly_the_listed_episodes(runner, pendulum_data,
                                                                      tmp_path):
    ids = list(load_dataset(pendulum_data, PENDULUM).ids)
    split = _split_file(tmp_path / "split.json", ids, range(6), (6, 7), (8, 9))
    run = tmp_path / "run"
    _ok(_train(runner, pendulum_data, run, "--split", str(split)))
    config = json.loads((run / "config.json").read_text())
    assert config["split"] == {"train": ids[:6], "val": ids[6:8], "test": ids[8:10]}
    held = _split_file(tmp_path / "held.json", ids, (), (), (10, 11))
    result = _ok(runner.invoke(main, ["evaluate", "--data", str(pendulum_data), str(run),
                                      "--split", str(held)]))
    # the table's window count is that of exactly the two listed episodes
    from hypermpc.data import make_windows
    from hypermpc.systems.pendulum.system import TINY

    data = load_dataset(pendulum_data, PENDULUM)
    n = len(make_windows(data.subset(ids[10:12]), TINY.history, TINY.horizon,
                         TINY.stride_test))
    assert f"| `const_l` | {n} |" in result.output
    _one_line_error(_train(runner, pendulum_data, tmp_path / "bad", "--split",
                           str(_split_file(tmp_path / "bad.json", ids, range(6), (5, 6), ()))),
                    "are in both train and val")


def test_evaluate_measures_improvements_against_a_present_baseline(runner, pendulum_data,
                                                                  const, tmp_path):
    hyper = tmp_path / "hyperpm"
    _ok(_train(runner, pendulum_data, hyper, "--init", str(const), model="hyperpm"))
    # const_s (the pendulum's reference) is absent: the first constant model is the baseline
    result = _ok(runner.invoke(main, ["evaluate", "--data", str(pendulum_data), str(hyper),
                                      str(const)]))
    assert "improvement vs const_l [%]" in result.output and "—" not in result.output.split(
        "`const_l`")[1].split("\n")[0]
    chosen = _ok(runner.invoke(main, ["evaluate", "--data", str(pendulum_data), str(hyper),
                                      str(const), "--reference", "hyperpm"]))
    assert "improvement vs hyperpm [%]" in chosen.output
    _one_line_error(runner.invoke(main, ["evaluate", "--data", str(pendulum_data), str(hyper),
                                         "--reference", "nope"]), "--reference nope")
    assert os.path.exists(const / "best.eqx")


def test_improve_over_seeds_of_a_one_seed_folder_names_the_folder_it_needs(runner, tmp_path):
    run = tmp_path / "quick"
    (run / "data").mkdir(parents=True)
    (run / "runs" / "hyperpm").mkdir(parents=True)
    result = runner.invoke(main, ["improve", "pendulum", "--run", str(run), "--seeds", "0,1",
                                  "--controllers", "hyperpm", "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert f"--run {run}: no seed_0 folder" in result.output
    assert "reproduce --seeds" in result.output
    assert not (tmp_path / "out").exists()  # nothing written
