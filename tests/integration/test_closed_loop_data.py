"""Closed-loop episodes as data: `control --log-data` writes what HyperMPC met — states,
applied controls, hidden signals and the planned controls the predictor was given — as a
dataset that loads and windows like any other, with the plans as an alternative future."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from hypermpc.cli import main
from hypermpc.data import FutureControls, load_dataset, make_windows

TOY = f"{Path(__file__).resolve().parent.parent / 'toy_system.py'}:TOY"


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from toy_system import generate_toy_data

    root = tmp_path_factory.mktemp("closed_loop_data")
    data = generate_toy_data(root / "data", 12, seed=0)
    runner = CliRunner()
    run = root / "const_l"
    result = runner.invoke(main, ["train", TOY, "--model", "const_l", "--data", str(data),
                                  "--out", str(run), "--preset", "tiny"])
    assert result.exit_code == 0, result.output
    out = root / "control"
    result = runner.invoke(main, ["control", TOY, "--model", str(run), "--out", str(out),
                                  "--preset", "tiny", "--log-data", "--force"])
    assert result.exit_code == 0, result.output
    return run, out


def test_control_log_data_writes_a_dataset_of_the_predictors_model(logged):
    from toy_system import CART

    run, out = logged
    report = json.loads((out / "control.json").read_text())
    assert report["data"] == "data"
    dataset = load_dataset(out / "data", CART)
    settings = report["settings"]
    steps = round(settings["episode_s"] / settings["dt"])
    assert len(dataset) == settings["n_episodes"]
    config = json.loads((run / "config.json").read_text())
    for episode, record in zip(dataset, report["episodes"], strict=True):
        assert len(episode) == steps
        np.testing.assert_allclose(episode.states[0], record["x0"][:2])  # the initial state
        assert set(episode.extras) == {"mass"}  # the plant's hidden signal
        assert episode.planned.shape == (steps, config["horizon"], 1)
        np.testing.assert_array_equal(episode.planned[0], 0.0)  # no plan before the first


def test_windows_take_the_applied_or_the_planned_controls_as_their_future(logged):
    from toy_system import CART

    _, out = logged
    dataset = load_dataset(out / "data", CART)
    applied = make_windows(dataset, 5, 10, stride=3)
    planned = make_windows(dataset, 5, 10, stride=3, future=FutureControls.PLANNED)
    np.testing.assert_array_equal(applied.states, planned.states)
    np.testing.assert_array_equal(applied.history_controls, planned.history_controls)
    episode = dataset[0]
    i = applied.start[0]
    np.testing.assert_array_equal(planned.controls[0], episode.planned[i, :10])
    np.testing.assert_array_equal(applied.controls[0], episode.controls[i:i + 10])
    # the plan given at step i starts with the control the MPC then applied, near enough
    assert not np.array_equal(planned.controls, applied.controls)
