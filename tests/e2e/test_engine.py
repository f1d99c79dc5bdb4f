"""The experiment engine end to end on a toy system that runs in seconds: a user's system
file, named on the command line, through ``reproduce`` (data, every predictor, the closed
loop with an oracle, checks, report, figures), seeds and reuse."""

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from hypermpc.cli import main

TOY = f"{Path(__file__).resolve().parent.parent / 'toy_system.py'}:TOY"
PREDICTORS = ["const_l", "const_s", "hd_s", "hd_l", "res", "hyperpm", "hyperpm_eac"]


def _reproduce(out, *extra):
    result = CliRunner().invoke(main, ["reproduce", TOY, "--preset", "tiny", "--out", str(out),
                                       *extra])
    assert result.exit_code == 0, result.output
    return result.output


def test_a_toy_system_runs_the_whole_experiment_and_reuses_its_runs(toy_experiment):
    out = toy_experiment
    results = json.loads((out / "results.json").read_text())
    assert results["system"] == "toy" and results["preset"] == "tiny"
    # the default system's table order; improvements against the declared reference
    assert sorted(results["prediction"]) == sorted(PREDICTORS)
    assert results["prediction"]["const_s"]["improvement_pct"] == 0.0
    for row in results["prediction"].values():
        assert row["n_windows"] == results["settings"]["n_windows_test"] > 0
        assert np.isfinite(row["error_mean"]) and set(row["rmse"]) == {"p", "v"}
    assert list(results["mpc"]) == ["const_l", "hyperpm", "oracle"]
    for row in results["mpc"].values():
        assert row["n_episodes"] == 2 and 0.0 <= row["success_rate"] <= 1.0
        assert row["cost_mean"] > 0 and row["solver_builds"] == 1
    # every predictor's mass over the horizon against the plant's, and the held truth's
    anticipation = results["anticipation"]
    assert set(anticipation) == set(PREDICTORS) | {"truth_held"}
    for row in anticipation.values():
        assert row["windows"] == results["settings"]["n_windows_test"]
        assert len(row["r2_mass_by_step"]) == results["settings"]["horizon"]
    assert anticipation["truth_held"]["r2_mass_by_step"][0] == 1.0
    assert "## Anticipation" in (out / "report.md").read_text()
    [check] = results["checks"]
    assert check["subject"] == "hyperpm" and isinstance(check["met"], bool)
    assert results["settings"]["n_episodes"] == 12
    assert set(results["training"]) == set(PREDICTORS)
    report = (out / "report.md").read_text()
    assert "# A cart whose load comes and goes (tiny preset)" in report
    assert "## Hold a position" in report
    for figure in results["figures"]:
        assert (out / figure).stat().st_size > 5_000
    assert "figures/learning_curves.png" in results["figures"]
    # a second run keeps every completed run of the same configuration and data
    output = _reproduce(out, "--reuse-runs")
    assert output.count("completed (reused)") == len(PREDICTORS)
    again = json.loads((out / "results.json").read_text())
    assert again["prediction"] == results["prediction"]


def test_seeds_give_mean_and_std_across_training_seeds(tmp_path):
    out = tmp_path / "seeds"
    _reproduce(out, "--seeds", "0,1")
    summary = json.loads((out / "results.json").read_text())
    assert summary["seeds"] == [0, 1]
    row = summary["prediction"]["hyperpm"]["error_mean"]
    per_seed = [json.loads((out / f"seed_{s}" / "results.json").read_text())["prediction"]
                ["hyperpm"]["error_mean"] for s in (0, 1)]
    assert row["per_seed"] == {"0": per_seed[0], "1": per_seed[1]}
    assert row["mean"] == np.mean(per_seed) and row["std"] == np.std(per_seed)
    assert set(summary["mpc"]) == {"const_l", "hyperpm", "oracle"}
    r2 = summary["anticipation"]["hyperpm"]["r2_mass"]  # a section's numbers across seeds too
    assert r2["n"] == 2 and r2["mean"] == np.mean(list(r2["per_seed"].values()))
    assert "## Anticipation" in (out / "report.md").read_text()


def test_improve_learns_from_its_own_closed_loop_and_resumes_with_the_same_numbers(
        toy_experiment, tmp_path):
    from hypermpc.experiment.improve_gate import better

    out, rounds = toy_experiment, tmp_path / "improve"

    def improve():
        result = CliRunner().invoke(main, [
            "improve", TOY, "--preset", "tiny", "--run", str(out), "--out", str(rounds),
            "--rounds", "1", "--controllers", "const_l,hyperpm", "--episodes", "2",
            "--epochs", "1", "--accept", "better"])
        assert result.exit_code == 0, result.output
        return json.loads((rounds / "improve.json").read_text())

    results = improve()
    assert [r["round"] for r in results["rounds"]] == [0, 1]
    for row in results["rounds"]:
        assert set(row["held_out"]) == set(row["prediction"]) == {"const_l", "hyperpm"}
        for m in row["held_out"].values():
            assert {"cost_mean", "success_rate", "solver_failure_rate"} <= set(m)
    # round 0 is the offline runs on the held-out initial conditions: the reproduce's own
    offline = json.loads((out / "results.json").read_text())["mpc"]
    assert results["rounds"][0]["held_out"]["hyperpm"]["cost_mean"] == \
        offline["hyperpm"]["cost_mean"]
    # round 1's candidates were fine-tuned from round 0's weights on the original training
    # episodes and their own closed loop's, logged from other initial conditions
    config = json.loads((rounds / "round_1" / "candidates" / "hyperpm" / "config.json"
                         ).read_text())
    assert config["weights_run"] == str(out / "runs" / "hyperpm")
    # and then drove those same episodes: the round's run is the one that drove them better
    for name in ("const_l", "hyperpm"):
        run = rounds / "round_1" / "runs" / name
        decision = json.loads((run / "acceptance.json").read_text())
        assert results["rounds"][1]["acceptance"][name] == {
            "accepted": float(decision["accepted"]),
            "candidate_cost": decision["candidate"]["cost_mean"],
            "current_cost": decision["current"]["cost_mean"]}
        assert decision["current"]["cost_mean"] == \
            results["rounds"][0]["training_loop"][name]["cost_mean"]
        assert decision["accepted"] == better(decision["candidate"], decision["current"])
        chosen = rounds / "round_1" / "candidates" / name if decision["accepted"] \
            else out / "runs" / name
        assert (run / "best.eqx").read_bytes() == (chosen / "best.eqx").read_bytes()
    split = json.loads((rounds / "round_1" / "data" / "hyperpm" / "split.json").read_text())
    logged = [i for i in split["train"] if i.startswith("cl0_")]
    assert len(logged) == 2 and not any(i.startswith("cl") for i in split["test"])
    report = (rounds / "report.md").read_text()
    assert "| 1 |" in report and re.search(r"\| (yes|no) \(\d", report)  # the gate's choice
    assert (rounds / "cost_by_round.png").stat().st_size > 10_000  # the figure is drawn
    # run again (as after an interruption): the fine-tuned runs are kept, the numbers agree
    again = improve()

    def numbers(rows):  # what the closed loops, the gate and the evaluation decide (not times)
        return [({n: (m["cost_mean"], m["success_rate"], m["solver_failure_rate"])
                  for n, m in r["held_out"].items()}, r["prediction"], r.get("acceptance"))
                for r in rows]

    assert numbers(again["rounds"]) == numbers(results["rounds"])
    # every round's runs are also scored on the data of their own held-out closed loop
    for row in results["rounds"]:
        assert set(row["closed_loop"]) == {"const_l", "hyperpm"}
        assert all(np.isfinite(v["error_mean"]) and v["error_mean"] > 0
                   for v in row["closed_loop"].values())
    assert (rounds / "round_0" / "held_out" / "hyperpm" / "planned.npz").is_file()
    # and what each round's held-out loop drove like, against the original training data
    driven = json.loads((rounds / "data_by_round.json").read_text())
    assert set(driven["rounds"]) == {"0", "1"} and set(driven["original"]) == \
        set(driven["signals"]["states"]) | set(driven["signals"]["controls"])
    for row in driven["rounds"].values():
        assert set(row) == {"const_l", "hyperpm"}
        for stats in row.values():
            assert all(0.0 <= stats[u]["at_max"] <= 1.0 for u in driven["signals"]["controls"])
    # and their constant parameters are recorded by name: round 0's are the offline runs'
    params = json.loads((out / "runs" / "const_l" / "config.json").read_text())[
        "model_signature"]["parameters"]
    for row in results["rounds"]:
        assert {n: list(t) for n, t in row["theta_const"].items()} == \
            {"const_l": params, "hyperpm": params}
    # fine-tuning moved const_l's θ; the round holds it if the gate took the candidate
    moved = results["rounds"][0]["theta_const"]["const_l"] != \
        results["rounds"][1]["theta_const"]["const_l"]
    assert moved == bool(results["rounds"][1]["acceptance"]["const_l"]["accepted"])
    assert (rounds / "round_1" / "candidates" / "const_l" / "best.eqx").read_bytes() != \
        (out / "runs" / "const_l" / "best.eqx").read_bytes()


def test_improve_over_training_seeds_on_planned_controls_gives_mean_and_std(
        toy_experiment, tmp_path):
    # (fine-tuned at another learning rate, HyperPM's anchor θ_const held, on 3 held-out
    # episodes instead of the task's 2)
    # a reproduce --seeds folder: seed_S/runs beside the shared data (both seeds start from
    # the same weights here; their fine-tuning seeds differ)
    run, out = tmp_path / "seeds", tmp_path / "improve"
    run.mkdir()
    (run / "data").symlink_to(toy_experiment / "data")
    for s in (0, 1):
        (run / f"seed_{s}").mkdir()
        (run / f"seed_{s}" / "runs").symlink_to(toy_experiment / "runs")
    result = CliRunner().invoke(main, [
        "improve", TOY, "--preset", "tiny", "--run", str(run), "--out", str(out),
        "--rounds", "1", "--controllers", "hyperpm", "--episodes", "2", "--epochs", "1",
        "--seeds", "0,1", "--future", "planned", "--log-weight", "2", "--lr", "0.002",
        "--freeze-theta-const", "--held-out", "3"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "improve.json").read_text())
    assert summary["seeds"] == [0, 1] and summary["settings"]["future"] == "planned"
    assert summary["settings"]["held_out"] == 3
    for s, r in ((0, 0), (1, 1)):
        held = pd.read_parquet(out / f"seed_{s}" / f"round_{r}" / "held_out" / "hyperpm" /
                               "episodes.parquet")
        assert held["episode"].nunique() == 3
    per_seed = [json.loads((out / f"seed_{s}" / "improve.json").read_text()) for s in (0, 1)]
    first = next(iter(per_seed[0]["rounds"][1]["theta_const"]["hyperpm"]))
    for section, field in (("held_out", "cost_mean"), ("prediction", "error_mean"),
                           ("closed_loop", "error_mean"), ("theta_const", first)):
        for r in (0, 1):
            stat = summary["rounds"][r][section]["hyperpm"][field]
            values = [p["rounds"][r][section]["hyperpm"][field] for p in per_seed]
            assert stat["per_seed"] == {"0": values[0], "1": values[1]}
            assert stat["mean"] == pytest.approx(np.mean(values))
            assert stat["std"] == pytest.approx(np.std(values))
    # round 0 is the same offline run for both seeds; round 1 fine-tuned with seed S on
    # windows whose horizon holds the plans (the original episodes' plans: what was applied)
    assert summary["rounds"][0]["held_out"]["hyperpm"]["cost_mean"]["std"] == 0.0
    for s in (0, 1):
        config = json.loads((out / f"seed_{s}" / "round_1" / "runs" / "hyperpm" /
                             "config.json").read_text())
        assert config["train"]["seed"] == s and config["train_future"] == "planned"
        assert config["train"]["lr"] == 0.002 and config["train"]["freeze_theta_const"]
        theta = [r["theta_const"]["hyperpm"] for r in per_seed[s]["rounds"]]
        assert theta[1] == theta[0]  # the anchor held
        assert (out / f"seed_{s}" / "round_1" / "data" / "hyperpm" / "planned.npz").is_file()
        split = json.loads((out / f"seed_{s}" / "round_1" / "data" / "hyperpm" /
                            "split.json").read_text())
        assert len([i for i in split["train"] if i.startswith("cl0_")]) == 2 * 2  # weight 2
    assert "± " in (out / "report.md").read_text()
    assert (out / "cost_by_round.png").stat().st_size > 10_000
