"""Every built-in system's whole experiment on tiny settings: ``hypermpc reproduce``."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from hypermpc.cli import main
from hypermpc.models.car import front_normal_force


def test_pendulum_reproduce_tiny_writes_results_report_and_figures(pendulum_tiny):
    out = pendulum_tiny
    results = json.loads((out / "results.json").read_text())
    assert results["system"] == "pendulum" and results["preset"] == "tiny"
    names = ["const_s", "const_l", "hd_s", "hd_l", "res", "hyperpm", "hyperpm_eac"]
    assert list(results["prediction"]) == names
    for row in results["prediction"].values():
        assert {"error_mean", "error_std", "improvement_pct", "n_windows"} <= set(row)
    assert results["prediction"]["const_s"]["improvement_pct"] == 0.0
    assert results["timing"]["total_s"] > 0
    report = (out / "report.md").read_text()
    assert "0.447" in report and "`hyperpm`" in report  # the paper's number beside ours
    for png in ("prediction_rollouts.png", "hyperpm_parameters.png", "mpc_swingup.png",
                "mpc_hyperpm_parameters.png"):
        assert (out / "figures" / png).stat().st_size > 10_000
    mpc = results["mpc"]
    assert list(mpc) == ["const_s", "const_l", "hd_s", "hd_l", "hyperpm", "hyperpm_eac",
                         "oracle"]
    keys = {"cost_mean", "cost_std", "success_rate", "solver_failure_rate", "solve_ms_median",
            "solve_ms_p95", "inference_ms_median", "n_episodes"}
    for row in mpc.values():
        assert keys <= set(row) and row["n_episodes"] == 2
        assert 0.0 <= row["success_rate"] <= 1.0 and row["cost_mean"] > 0
        assert row["solver_builds"] == 1  # built once per controller, not per step
    assert "Swing-up MPC" in report and "34.98 ± 7.21" in report
    checks = {(c["section"], c["subject"], c["metric"]) for c in results["checks"]}
    assert ("prediction", "hyperpm", "error_mean") in checks
    assert ("mpc", "const_s", "success_rate") in checks
    assert all(isinstance(c["met"], bool) for c in results["checks"])



def test_drone_reproduce_tiny_runs_every_predictor_and_controller(tmp_path):
    out = tmp_path / "drone"
    result = CliRunner().invoke(main, ["reproduce", "drone", "--preset", "tiny", "--out",
                                       str(out)])
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    names = ["const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac", "hyperpm_dob", "res",
             "hd_l_res", "hyperpm_res"]
    assert list(results["prediction"]) == names
    assert results["prediction"]["const_l"]["improvement_pct"] == 0.0
    controllers = ["const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac", "hyperpm_dob",
                   "oracle", "res", "hd_l_res", "hyperpm_res", "oracle_res"]
    assert list(results["mpc"]) == controllers
    for row in results["mpc"].values():
        assert row["n_episodes"] == 1 and np.isfinite(row["cost_mean"])
        assert row["position_rmse_median"] >= 0
    rows = results["prediction_by_base"]
    assert rows["hyperpm_res"]["base"] == "res" and rows["hyperpm"]["base"] == "const_l"
    assert rows["res"]["improvement_pct"] == 0.0
    # the nominal-base predictors' forces against the needed force, and the held truth
    anticipation = results["anticipation"]
    assert set(anticipation) == {"const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac",
                                 "hyperpm_dob", "truth_held"}
    for row in anticipation.values():
        assert len(row["r2_horizontal_by_step"]) == results["settings"]["horizon"]
    assert anticipation["truth_held"]["r2_horizontal_by_step"][0] == 1.0
    assert results["training"]["dob"]["epochs_run"] == 1  # nothing to train: scored once
    relative = results["tracking_relative"]
    assert relative["const_l"]["cost_relative_to_const_l"] == 1.0
    # the residual runs carry the frozen network and predict only the three forces
    config = json.loads((out / "runs" / "hyperpm_res" / "config.json").read_text())
    assert config["predictor"]["residual"]["outputs"] == [7, 8, 9]
    assert config["init_run"].endswith("res")
    report = (out / "report.md").read_text()
    for text in ("0.0176", "Prediction by base model", "docs/drone.md", "`oracle_res`"):
        assert text in report
    for png in ("prediction_rollouts.png", "hyperpm_forces.png", "mpc_tracking.png",
                "mpc_tracking_3d.png", "mpc_hyperpm_parameters.png"):
        assert (out / "figures" / png).stat().st_size > 10_000



def test_f1tenth_reproduce_tiny_writes_results_report_and_figures(tmp_path, f1tenth_csv):
    CSV, out = f1tenth_csv, tmp_path / "repro"
    result = CliRunner().invoke(main, ["reproduce", "f1tenth", "--preset", "tiny", "--out",
                                       str(out), "--data", str(CSV)])
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    assert results["system"] == "f1tenth" and results["preset"] == "tiny"
    names = ["const_s", "const_l", "hd_s", "hd_l", "res", "hyperpm", "hyperpm_eac"]
    assert list(results["prediction"]) == names
    for row in results["prediction"].values():
        assert {"error_mean", "error_std", "improvement_pct", "n_windows", "rmse"} <= set(row)
        assert row["n_windows"] == results["settings"]["n_windows_test"] > 0
    assert results["prediction"]["const_s"]["improvement_pct"] == 0.0
    assert results["timing"]["total_s"] > results["timing"]["pool_s"] > 0
    assert set(results["training"]) == set(names) | {"hyperpm_sigma0.05", "hyperpm_sigma0.2"}
    checks = {(c["subject"], c["op"], c["reference"]): c for c in results["checks"]}
    assert set(checks) == {("hyperpm", "<=", "const_l"), ("hd_s", ">", "const_s"),
                           ("hyperpm", "<", "hyperpm_eac")}
    c = checks[("hyperpm", "<=", "const_l")]
    pred = results["prediction"]
    assert c["ratio"] == pytest.approx(pred["hyperpm"]["error_mean"]
                                       / pred["const_l"]["error_mean"])
    assert c["met"] == (c["ratio"] <= 0.85) and c["paper"] == 0.695
    assert set(results["eac_ablation"]) == {"hyperpm", "hyperpm_eac", "hd_l"}
    sigma = results["sigma_ablation"]
    assert set(sigma) == {"0.05", "0.2", "0.5"} and sigma["0.5"]["run"] == "hyperpm"
    for row in sigma.values():
        assert row["final_train_loss"] > 0 and row["best_val_error"] > 0
        assert row["train_error_noise_free"] > 0
    load = results["load_transfer"]["hyperpm"]
    assert {"h_cg_m", "h_cg_plausible", "pearson", "pearson_by_lead", "l_r_const_l",
            "f_zf_const_l"} <= set(load)
    assert len(load["pearson_by_lead"]) == results["settings"]["horizon"]
    assert load["f_zf_const_l"] == pytest.approx(front_normal_force(load["l_r_const_l"]))
    report = (out / "report.md").read_text()
    for text in ("0.0123", "0.01168", "σ_robust", "h_cg", "Pearson", "Why our numbers differ",
                 "docs/f1tenth.md"):
        assert text in report
    for png in ("prediction_rollouts.png", "hyperpm_l_r.png", "load_transfer.png",
                "learning_curves.png", "sigma_ablation.png"):
        assert (out / "figures" / png).stat().st_size > 10_000
    assert (out / "runs" / "hyperpm_sigma0.05" / "best.eqx").exists()

