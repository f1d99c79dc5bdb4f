"""The F1TENTH system through the CLI: train on the real logs with the fixed split, evaluate."""

import json

from click.testing import CliRunner

from hypermpc.cli import main
from hypermpc.systems.f1tenth import F1TENTH_SPLIT, load_f1tenth


def test_train_and_evaluate_on_the_real_logs(tmp_path, f1tenth_csv):
    CSV = f1tenth_csv
    runner = CliRunner()
    run = tmp_path / "const_l"
    result = runner.invoke(main, ["train", "f1tenth", "--model", "const_l", "--data", str(CSV),
                                  "--out", str(run), "--preset", "tiny"])
    assert result.exit_code == 0, result.output
    config = json.loads((run / "config.json").read_text())
    assert config["split"] == F1TENTH_SPLIT  # the data README's split, not a random one
    assert config["model"] == "single_track" and config["horizon"] == 85
    result = runner.invoke(main, ["evaluate", "--data", str(CSV), str(run), "--json",
                                  str(tmp_path / "pred.json")])
    assert result.exit_code == 0, result.output
    pred = json.loads((tmp_path / "pred.json").read_text())["const_l"]
    # every window of 50 + 85 samples at stride 5 inside the 3 test runs
    data = load_f1tenth(CSV)
    expected = sum((len(ep) - 135) // 5 + 1 for ep in data.subset(F1TENTH_SPLIT["test"]))
    assert pred["n_windows"] == expected
    assert 0 < pred["error_mean"] < 0.2
    assert set(pred["rmse"]) == {"v_x", "v_y", "r"}
