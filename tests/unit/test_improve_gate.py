"""``improve``'s gate (``--accept better``: the rule, which run becomes the round's) and its
per-round data statistics."""

import json

import numpy as np
import pytest

import hypermpc.experiment.job_functions as job_functions
from hypermpc.errors import ConfigError
from hypermpc.experiment.improve import ImproveSettings
from hypermpc.experiment.improve_gate import DECISION_FILE, Acceptance, GateJob, better, gate_job
from hypermpc.experiment.job_functions import ControlJob


def _summary(cost, success=1.0):
    return {"cost_mean": cost, "success_rate": success, "solver_failure_rate": 0.0}


def test_the_rule_needs_a_lower_cost_and_no_lower_success():
    assert better(_summary(1.0), _summary(2.0))
    assert better(_summary(1.0, 0.9), _summary(2.0, 0.8))
    assert not better(_summary(2.0), _summary(2.0))  # not lower
    assert not better(_summary(1.0, 0.8), _summary(2.0, 0.9))  # cheaper but fails more
    assert ImproveSettings(accept="better").accept is Acceptance.BETTER
    with pytest.raises(ConfigError, match="--accept"):
        ImproveSettings(accept="sometimes")


@pytest.mark.parametrize("candidate_cost, accepted", [(1.0, True), (3.0, False)])
def test_the_round_run_is_a_copy_of_the_chosen_run_and_its_decision_is_kept(
        tmp_path, monkeypatch, candidate_cost, accepted):
    runs = {}
    for name in ("candidate", "current"):
        runs[name] = tmp_path / name
        runs[name].mkdir()
        (runs[name] / "best.eqx").write_text(name)
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps(_summary(2.0)))
    driven = []

    def control(job):  # the candidate's closed loop, not logged
        driven.append(job)
        return {"summary": _summary(candidate_cost)}

    monkeypatch.setattr(job_functions, "control_job", control)
    job = GateJob(ControlJob("toy", "task", "tiny", "hyperpm", str(runs["candidate"]),
                             overrides={"seed": 1001}, log_data="logs"),
                  str(runs["current"]), str(summary), str(tmp_path / "round_1"))
    decision = gate_job(job)
    assert decision["accepted"] is accepted
    assert decision["candidate"]["cost_mean"] == candidate_cost
    assert decision["current"]["cost_mean"] == 2.0
    assert [(j.run_dir, j.overrides, j.log_data) for j in driven] == \
        [(str(runs["candidate"]), {"seed": 1001}, None)]
    out = tmp_path / "round_1"
    assert (out / "best.eqx").read_text() == ("candidate" if accepted else "current")
    assert json.loads((out / DECISION_FILE).read_text()) == decision
    assert not list(tmp_path.glob(".*.tmp"))
    # run again (a resumed improve): the recorded decision, nothing driven again
    assert gate_job(job) == decision and len(driven) == 1


def test_signal_stats_give_each_signals_p95_magnitude_spread_and_share_at_the_maximum():
    from hypermpc.experiment.improve_data import signal_stats

    states = np.column_stack([np.linspace(-10.0, 10.0, 201), np.full(201, 3.0)])
    controls = np.concatenate([np.full(50, -2.0), np.full(151, 0.5)])[:, None]
    stats = signal_stats(states, controls, ["q", "dq"], ["u"], control_max=np.array([2.0]))
    assert stats["q"]["abs_p95"] == pytest.approx(9.5)
    assert stats["dq"] == {"abs_p95": 3.0, "std": 0.0}
    assert stats["u"]["at_max"] == pytest.approx(50 / 201)  # |u| ≥ 0.98 × 2 only at -2
    assert stats["u"]["std"] == pytest.approx(np.std(controls))


@pytest.mark.parametrize("accepted", [True, False])
def test_a_gated_rounds_held_out_loop_is_copied_where_the_current_run_was_kept(
        tmp_path, monkeypatch, accepted):
    from hypermpc.experiment.improve_gate import HeldOutJob, held_out_job

    run = tmp_path / "round_2_run"
    run.mkdir()
    (run / DECISION_FILE).write_text(json.dumps({"accepted": accepted}))
    previous = tmp_path / "round_1_held_out"
    previous.mkdir()
    (previous / "summary.json").write_text(json.dumps(_summary(5.0)))
    (previous / "episodes.parquet").write_text("the previous loop's episodes")
    driven = []

    def control(job):
        driven.append(job)
        return {"summary": _summary(4.0)}

    monkeypatch.setattr(job_functions, "control_job", control)
    log = tmp_path / "round_2_held_out"
    job = HeldOutJob(ControlJob("toy", "task", "tiny", "hyperpm", str(run),
                                log_data=str(log)), str(previous))
    result = held_out_job(job)
    if accepted:  # new weights: driven
        assert result["summary"]["cost_mean"] == 4.0 and driven == [job.control]
    else:  # the same weights from the same initial conditions: the previous loop's
        assert result["summary"]["cost_mean"] == 5.0 and not driven
        assert (log / "episodes.parquet").read_text() == "the previous loop's episodes"
        assert not list(tmp_path.glob(".*.tmp"))
