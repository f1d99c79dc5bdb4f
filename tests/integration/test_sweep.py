"""``hypermpc sweep``: one predictor per value of one setting, on the engine's job pool."""

import json

import pytest
from click.testing import CliRunner

from hypermpc.cli import main
from hypermpc.experiment import get_system
from hypermpc.experiment.sweep import parse_values, with_override
from hypermpc.training.run_config import RunConfig


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "data"
    result = CliRunner().invoke(main, ["generate", "pendulum", "--out", str(out), "--episodes",
                                       "12", "--seed", "1"])
    assert result.exit_code == 0, result.output
    return out


def test_values_take_the_type_of_the_setting_and_unknown_settings_list_the_valid_ones():
    preset = get_system("pendulum").preset("tiny")
    spec, train = preset.spec("hyperpm"), preset.train_config("hyperpm")
    assert parse_values(spec, train, "sigma_robust", "0.05, 0.5") == [0.05, 0.5]
    assert parse_values(spec, train, "gru_size", "8,16") == [8, 16]
    assert parse_values(spec, train, "last_point_on_const", "true,false") == [True, False]
    assert parse_values(spec, train, "lr", "1e-3") == [1e-3]
    new_spec, new_train = with_override(spec, train, "sigma_robust", 0.5)
    assert new_spec.architecture.sigma_robust == 0.5 and new_train == train
    assert with_override(spec, train, "lr", 1e-3)[1].lr == 1e-3
    with pytest.raises(ValueError, match="no such setting.*sigma_robust"):
        parse_values(spec, train, "sigma", "1")
    with pytest.raises(ValueError, match="'x' is not a int"):
        parse_values(spec, train, "gru_size", "8,x")
    with pytest.raises(ValueError, match="appears twice"):
        parse_values(spec, train, "sigma_robust", "0.1,0.1")


def test_sweep_trains_one_run_per_value_and_records_it(data, tmp_path):
    out = tmp_path / "sweep"
    result = CliRunner().invoke(main, [
        "sweep", "pendulum", "--model", "hyperpm", "--preset", "tiny", "--data", str(data),
        "--out", str(out), "--set", "sigma_robust=0.05,0.5", "--workers", "1"])
    assert result.exit_code == 0, result.output
    payload = json.loads((out / "sweep.json").read_text())
    assert payload["field"] == "sigma_robust" and payload["values"] == [0.05, 0.5]
    assert list(payload["runs"]) == ["sigma_robust=0.05", "sigma_robust=0.5"]
    for name, row in payload["runs"].items():
        config = RunConfig.read(out / "runs" / name)
        assert config.predictor.architecture.sigma_robust == row["value"]
        assert config.init_run == str(out / "runs" / "const_l")  # trained first, shared
        assert row["test"]["error_mean"] > 0 and row["status"] == "completed"
    errors = [r["best_val_error"] for r in payload["runs"].values()]
    assert errors[0] != errors[1]  # the value reached the training
    report = (out / "sweep.md").read_text()
    assert "| 0.05 |" in report and "| 0.5 |" in report
    # a second sweep into the same folder keeps completed runs with --reuse-runs
    again = CliRunner().invoke(main, [
        "sweep", "pendulum", "--model", "hyperpm", "--preset", "tiny", "--data", str(data),
        "--out", str(out), "--set", "sigma_robust=0.05,0.5", "--workers", "1", "--reuse-runs"])
    assert again.exit_code == 0, again.output
    assert "completed (reused)" in again.output
    assert json.loads((out / "sweep.json").read_text())["runs"]["sigma_robust=0.5"][
        "best_val_error"] == errors[1]
