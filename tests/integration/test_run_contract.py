"""Run directories, datasets and interruptions you can trust: every case of bad input,
interruption and concurrency gives a clear error or the right result — never a traceback,
lost data or a silent wrong number (from the CLI unless the case is a library call)."""

import json
import math
import os
import stat

import numpy as np
import pytest
from click.testing import CliRunner

from hypermpc._io import FolderLock, atomic_write_json
from hypermpc.cli import main
from hypermpc.experiment import get_system
from hypermpc.experiment.pipeline import train_run
from hypermpc.systems.pendulum.data import generate_pendulum_data
from hypermpc.training.checkpoint import RunHistory


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return generate_pendulum_data(tmp_path_factory.mktemp("contract") / "data", 12, seed=5,
                                  episode_s=1.0)


@pytest.fixture(scope="module")
def const(tmp_path_factory, data):
    run = tmp_path_factory.mktemp("runs") / "const_l"
    train_run(get_system("pendulum"), "const_l", data, run, preset_name="tiny")
    return run


def _train(runner, data, out, *extra, model="const_l"):
    return runner.invoke(main, ["train", "pendulum", "--model", model, "--data", str(data),
                                "--out", str(out), "--preset", "tiny", *extra])


def _ok(result):
    assert result.exit_code == 0, result.output
    return result


def _usage_error(result, *words):
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit), result.exception  # not a traceback
    for word in words:
        assert word in result.output, result.output
    return result


def test_a_second_writer_fails_at_once_naming_the_holder(runner, data, tmp_path):
    with FolderLock(tmp_path / "run", "run directory"):
        _usage_error(_train(runner, data, tmp_path / "run"), "being written by pid",
                     str(os.getpid()))
    with FolderLock(tmp_path / "ds", "dataset"):
        _usage_error(runner.invoke(main, ["generate", "pendulum", "--out",
                                          str(tmp_path / "ds"), "--episodes", "2"]),
                     "being written by")
    assert not (tmp_path / "ds" / "episodes.parquet").exists()
    _ok(_train(runner, data, tmp_path / "run"))  # the lock is gone with its holder


def test_ctrl_c_leaves_an_interrupted_run_that_reuse_trains_again(data, tmp_path):
    system, run = get_system("pendulum"), tmp_path / "run"

    def stop(record):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_run(system, "const_l", data, run, preset_name="tiny", on_epoch=stop)
    history = RunHistory.read(run)
    assert history.status == "interrupted" and "KeyboardInterrupt" in history.reason
    assert len(history.history) == 1 < history.epochs
    again = train_run(system, "const_l", data, run, preset_name="tiny", reuse=True)
    assert not again.reused and again.status == "completed"


def test_datasets_are_not_replaced_without_overwrite(runner, tmp_path):
    out = tmp_path / "ds"
    args = ["generate", "pendulum", "--out", str(out), "--episodes", "2", "--seed", "1"]
    _ok(runner.invoke(main, args))
    before = (out / "episodes.parquet").read_bytes()
    _usage_error(runner.invoke(main, args[:-1] + ["2"]), "holds a dataset generated with",
                 "--overwrite")
    assert (out / "episodes.parquet").read_bytes() == before
    _ok(runner.invoke(main, args + ["--overwrite"]))
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "mine.txt").write_text("keep me")
    _usage_error(runner.invoke(main, ["generate", "pendulum", "--out", str(tmp_path / "notes"),
                                      "--episodes", "2", "--overwrite"]), "other files")
    assert (tmp_path / "notes" / "mine.txt").read_text() == "keep me"


@pytest.mark.parametrize("command", ["generate", "train", "reproduce", "control"])
def test_an_out_under_a_regular_file_fails_before_any_work(runner, data, const, tmp_path,
                                                          command):
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = str(blocker / "sub")
    args = {"generate": ["generate", "pendulum", "--episodes", "2"],
            "train": ["train", "pendulum", "--model", "const_l", "--data", str(data)],
            "reproduce": ["reproduce", "pendulum", "--preset", "tiny", "--data", str(data)],
            "control": ["control", "pendulum", "--model", str(const)]}[command]
    _usage_error(runner.invoke(main, [*args, "--out", out]), "--out", "cannot write there")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_an_unwritable_out_fails_before_any_work(runner, data, tmp_path):
    locked = tmp_path / "ro"
    locked.mkdir()
    locked.chmod(stat.S_IRUSR | stat.S_IXUSR)
    _usage_error(_train(runner, data, locked / "run"), "cannot write there")


def test_truncated_run_files_are_named_with_the_fix(runner, data, tmp_path):
    run = tmp_path / "run"
    _ok(_train(runner, data, run))
    (run / "history.json").write_text('{"status": "comp')
    _usage_error(_train(runner, data, run, "--resume"), "history.json", "--overwrite")
    _ok(_train(runner, data, run, "--overwrite"))
    (run / "best.eqx").write_bytes((run / "best.eqx").read_bytes()[:10])
    _usage_error(runner.invoke(main, ["control", "pendulum", "--model", str(run), "--out",
                                      str(tmp_path / "ctl")]), "best.eqx", "truncated")
    (run / "resume.eqx").write_bytes(b"")
    _usage_error(_train(runner, data, run, "--resume", "--epochs", "3"), "resume.eqx")
    (run / "config.json").write_text("{")
    for args in (["control", "pendulum", "--model", str(run), "--out", str(tmp_path / "c")],
                 ["evaluate", "--data", str(data), str(run)]):
        _usage_error(runner.invoke(main, args), "config.json", "not valid JSON")
    (run / "config.json").write_text(json.dumps({"format_version": 1, "model": "pendulum"}))
    _usage_error(runner.invoke(main, ["evaluate", "--data", str(data), str(run)]),
                 "older hypermpc", "retrain")


def _evaluate(runner, data, *runs, json_out):
    _ok(runner.invoke(main, ["evaluate", "--data", str(data), *map(str, runs), "--json",
                             str(json_out)]))
    return json.loads(json_out.read_text())


def test_evaluate_keeps_runs_apart_and_refuses_other_data(runner, data, const, tmp_path):
    twin = tmp_path / "twin"
    _ok(_train(runner, data, twin, "--seed", "3"))
    # two runs of one predictor are two rows, named by their folders; --json may name a
    # folder that does not exist yet
    rows = _evaluate(runner, data, const, twin, json_out=tmp_path / "new" / "dir" / "p.json")
    assert set(rows) == {"const_l (const_l)", "const_l (twin)"}, rows
    # runs with other windows (tiny: 20 + 40 samples, quick: 50 + 250) are each evaluated on
    # their own windows, in either order
    long_data = generate_pendulum_data(tmp_path / "long", 12, seed=5, episode_s=4.0)
    short, quick = tmp_path / "tiny", tmp_path / "quick"
    _ok(_train(runner, long_data, short))
    _ok(runner.invoke(main, ["train", "pendulum", "--model", "const_s", "--data",
                             str(long_data), "--out", str(quick), "--epochs", "1"]))
    a = _evaluate(runner, long_data, short, quick, json_out=tmp_path / "a.json")
    b = _evaluate(runner, long_data, quick, short, json_out=tmp_path / "b.json")
    assert a == b and a["const_l"]["n_windows"] != a["const_s"]["n_windows"]
    assert a["const_l"]["improvement_pct"] is None  # other windows: no improvement claimed
    # same episode ids, other contents: refused, or evaluated with a warning when allowed
    other = generate_pendulum_data(tmp_path / "other", 12, seed=6, episode_s=1.0)
    _usage_error(runner.invoke(main, ["evaluate", "--data", str(other), str(const)]),
                 "not the data the run was trained on", "--allow-other-data")
    result = _ok(runner.invoke(main, ["evaluate", "--data", str(other), str(const),
                                      "--allow-other-data"]))
    assert "warning:" in result.output and "other contents" in result.output


def test_evaluate_split_all_takes_every_episode_of_held_out_data(runner, data, const, tmp_path):
    from hypermpc.data import load_dataset, make_windows
    from hypermpc.models import PENDULUM
    from hypermpc.training.checkpoint import load_run

    _, config = load_run(const)

    def n_windows(path):
        return len(make_windows(load_dataset(path, PENDULUM), config.history, config.horizon,
                                config.stride_test).start)

    held = generate_pendulum_data(tmp_path / "held", 3, seed=9, episode_s=1.0)
    result = _ok(runner.invoke(main, ["evaluate", "--data", str(held), str(const), "--split",
                                      "all", "--json", str(tmp_path / "held.json")]))
    assert "warning" not in result.output
    row = json.loads((tmp_path / "held.json").read_text())["const_l"]
    assert row["n_windows"] == n_windows(held) and math.isfinite(row["error_mean"])
    # the training data itself: every split at once, with a warning that it was trained on
    result = _ok(runner.invoke(main, ["evaluate", "--data", str(data), str(const), "--split",
                                      "all", "--json", str(tmp_path / "all.json")]))
    assert "warning:" in result.output and "trained on" in result.output
    assert json.loads((tmp_path / "all.json").read_text())["const_l"]["n_windows"] == \
        n_windows(data)


def test_control_refuses_a_run_that_never_improved_unless_forced(runner, const, tmp_path):
    run = tmp_path / "bad"
    run.mkdir()
    for name in ("config.json", "best.eqx", "resume.eqx"):
        (run / name).write_bytes((const / name).read_bytes())
    history = RunHistory.read(const)
    history.best_epoch, history.status, history.reason = -1, "diverged", "loss nan"
    history.write(run)
    args = ["control", "pendulum", "--model", str(run), "--out", str(tmp_path / "ctl"),
            "--episodes", "1", "--seconds", "0.05", "--nodes", "10"]
    _usage_error(runner.invoke(main, args), "diverged", "--force")
    assert not (tmp_path / "ctl" / "control.json").exists()
    _ok(runner.invoke(main, args + ["--force"]))
    _usage_error(runner.invoke(main, args + ["--force"]), "control.json exists", "--overwrite")


def test_too_many_episodes_are_refused_before_simulating(runner, tmp_path):
    _usage_error(runner.invoke(main, ["generate", "pendulum", "--out", str(tmp_path / "d"),
                                      "--episodes", "100000000"]), "GiB of memory")


def test_written_json_is_strict_and_files_follow_the_umask(tmp_path, const):
    old = os.umask(0o027)
    try:
        path = atomic_write_json(tmp_path / "x.json", {"a": math.inf, "b": [np.nan, 1.0],
                                                       "c": np.float32(2.0)})
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640

    def strict(text):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict {c}"))

    assert strict(path.read_text()) == {"a": None, "b": [None, 1.0], "c": 2.0}
    for name in ("config.json", "history.json"):
        strict((const / name).read_text())
    mode = stat.S_IMODE((const / "best.eqx").stat().st_mode)
    assert mode & 0o044, oct(mode)  # not 0600: readable as a normally created file
