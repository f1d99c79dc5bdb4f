"""The race closed loop: the Frenet HyperMPC drives the plant round a track, and the CLI."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import write_circle_track, write_constant_run

from hypermpc.cli import main
from hypermpc.models.car import SINGLE_TRACK
from hypermpc.mpc.closed_loop import run_episode
from hypermpc.mpc.controller import HyperMPC
from hypermpc.mpc.solver import build_solver
from hypermpc.systems.racing.race import Race, RaceConfig


def test_the_mpc_drives_round_a_circle_inside_its_bounds_feeding_the_history_at_100_hz(
        tmp_path):
    task = Race(RaceConfig(tracks=(str(write_circle_track(tmp_path / "circle.csv")),),
                           episode_s=3.0, n_episodes=1))
    solver = build_solver(task.ocp(SINGLE_TRACK), options=task.solver_options())
    histories = []

    def constant(states, controls, planned):  # the identified θ, recording what it is given
        histories.append(states)
        return np.tile(SINGLE_TRACK.nominal, (task.settings.n_nodes, 1))

    controller = HyperMPC(solver, constant, history_length=10, planned_length=85,
                          sample_time=0.01, nu=2, plan_controls=task.plan_controls,
                          delay=task.delay, stage_data=task.ocp_parameters,
                          initial_guess=task.initial_guess)
    episode = run_episode(controller, task.make_plant(), task, task.initial_conditions()[0])
    assert episode.failed_steps == 0
    assert episode.success and episode.score.metrics["track_exits"] == 0
    assert episode.score.metrics["progress"] > 3.0  # faster than 1 m/s on average
    # the plans' predictions 0.84 s ahead, scored against what followed: the identified
    # model on the plant is off by centimetres, not metres
    metrics = episode.score.metrics
    assert 0 < metrics["predicted_n_rmse"] < 0.1 and 0 < metrics["predicted_v_x_rmse"] < 1.0
    assert episode.score.cost == pytest.approx(
        episode.score.metrics["safety"] - episode.score.metrics["progress"])
    # three 10 ms samples a period: after four periods the 10-sample history holds none of
    # the pre-fill (fed once a period it would hold six copies of the first state)
    assert len(np.unique(histories[4].round(12), axis=0)) == 10
    np.testing.assert_allclose(np.abs(np.diff(episode.states[:, 0])).max() / task.period,
                               episode.states[:, 3].max(), rtol=0.3)  # s advances at v


def test_control_races_a_run_on_a_users_track_and_the_oracle_too(tmp_path):
    run = write_constant_run(tmp_path / "const", SINGLE_TRACK, SINGLE_TRACK.nominal,
                             system="racing")
    track = write_circle_track(tmp_path / "circle.csv")
    for extra, out in ((["--log-data"], "c"), (["--oracle", "oracle"], "o")):
        result = CliRunner().invoke(main, [
            "control", "racing", "--model", str(run), "--out", str(tmp_path / out),
            "--preset", "tiny", "--track", str(track), "--seconds", "0.9", *extra])
        assert result.exit_code == 0, result.output
        report = json.loads((tmp_path / out / "control.json").read_text())
        summary = report["mpc"][report["controller"]]
        assert summary["n_episodes"] == 2 and summary["solver_failure_rate"] == 0.0
        for key in ("lap_time", "safety", "track_exits", "progress"):
            assert f"{key}_mean" in summary and f"{key}_median" in summary
        assert summary["progress_mean"] > 0.9  # 0.9 s at about 2 m/s
    # the logged episodes are at the predictor's 10 ms: three rows a 30 ms period, the
    # measured wheel speed and steering as controls, the plans shifted to each row
    from hypermpc.data import load_dataset

    logged = load_dataset(tmp_path / "c" / "data", SINGLE_TRACK)
    assert logged.schema.sample_time == pytest.approx(0.01)
    episode = logged.episodes[0]
    assert len(episode.states) == 3 * 30  # 0.9 s
    assert np.all(np.diff(episode.states[:, 0]) < 0.2)  # consecutive 10 ms samples
    assert episode.planned.shape[0] == len(episode.states)
    np.testing.assert_allclose(episode.planned[1, :-1], episode.planned[0, 1:])
    bad = CliRunner().invoke(main, ["control", "racing", "--model", str(run), "--out",
                                    str(tmp_path / "x"), "--preset", "tiny", "--track",
                                    str(tmp_path / "missing.csv")])
    assert bad.exit_code != 0 and "missing.csv" in bad.output
