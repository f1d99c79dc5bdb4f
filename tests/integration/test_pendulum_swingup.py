"""The pendulum swing-up task: oracle, cost, initial states, OCP layout, closed loop."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import assert_close, write_constant_run

from hypermpc.models import PENDULUM
from hypermpc.mpc import build_solver
from hypermpc.mpc.closed_loop import Plant, run_controller
from hypermpc.systems.pendulum.sim import MOTOR_INERTIA
from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig, stage_costs

TINY = SwingUpConfig(n_nodes=30, episode_s=0.3, n_episodes=2)


class FakePlant(Plant):
    contact = 1.0

    def reset(self, initial):
        return initial

    def step(self, control):
        return control

    def hidden(self):
        return {"contact": self.contact}


def test_oracle_zeroes_the_gear_ratio_only_while_the_gears_are_apart():
    plant = FakePlant()
    theta = np.array([1.0, 0.5, 0.1, 0.001, 1.7])
    oracle = SwingUp(replace(TINY, n_nodes=8)).oracle("oracle", theta, plant)
    assert_close(oracle(None, None, None), np.tile(theta, (8, 1)), rtol=0)
    plant.contact = 0.0
    out = oracle(None, None, None)
    assert_close(out[:, 4], np.zeros(8), rtol=0)
    assert_close(out[:, :4], np.tile(theta[:4], (8, 1)), rtol=0)


def test_stage_cost_wraps_the_angle_and_initial_states_are_seeded():
    x = np.array([[np.pi, 0, 0], [-np.pi, 0, 0], [3 * np.pi, 0, 0], [0.0, 0, 0]])
    costs = stage_costs(x, np.zeros(4), TINY)
    assert_close(costs[:3], np.zeros(3), atol=1e-20)
    assert_close(costs[3], np.pi ** 2, rtol=1e-12)
    a, b = SwingUp(TINY).initial_conditions(), SwingUp(TINY).initial_conditions()
    assert_close(a, b, rtol=0)
    assert a.shape == (2, 2)
    assert np.all(np.abs(a[:, 0]) <= np.pi / 2) and np.all(np.abs(a[:, 1]) <= 0.5)


def test_swing_up_torque_bound_is_soft_between_node_two_and_the_last_node():
    config = replace(TINY, n_nodes=6)
    tr = SwingUp(config).ocp().transcription
    stride = 3 + 1 + 1  # x, u = dτ/dt, one slack per node
    tau_upper = [tr.w_upper[k * stride + 2] for k in range(1, 6)] + [tr.w_upper[-1]]
    assert tau_upper == [1.0, np.inf, np.inf, np.inf, np.inf, 1.0]  # nodes 1 … 6
    slack_upper = [tr.w_upper[k * stride + 4] for k in range(6)]
    assert slack_upper == [0.0, 0.0, np.inf, np.inf, np.inf, np.inf]
    assert tr.ng == (0, 0, 2, 2, 2, 2, 0)
    hard = SwingUp(replace(config, soft_torque=None)).ocp()
    assert hard.n_soft == 0 and hard.transcription.w_upper[3 * 4 + 2] == 1.0  # node 3


def test_score_is_the_dt_weighted_cost_of_the_recorded_states_and_torque_rates():
    task = SwingUp(TINY)
    states = np.array([[0.0, 0.0, 0.0], [0.1, 1.0, 0.5], [np.pi, 0.0, 0.5]])
    applied = np.array([[0.5], [0.5]])
    score = task.score(states, applied)
    rates = np.array([50.0, 0.0])  # (0.5 − 0) / 0.01, then no change
    expected = TINY.dt * stage_costs(states[:2], rates, TINY).sum()
    assert_close(score.cost, expected, rtol=1e-14)
    assert score.metrics["final_cost"] < TINY.success_threshold and score.success


def exact_no_backlash_theta() -> np.ndarray:
    """θ = [m, l, b, f, gr] of the analytic model that equals the simulator without
    backlash: the rod (1 kg, 0.5 m, 0.02 m thick) turns with the rotor, I = m (l²/3 + r²/4)
    + I_m; the model's gravity term 3g / (2 l) = m g (l/2) / I and input gain 3 / (m l²) =
    1 / I (gr = 1); viscous friction 0.05 N m s/rad, no dry friction."""
    inertia = 0.5**2 / 3 + 0.01**2 / 4 + MOTOR_INERTIA
    l_model = 3 * inertia / 0.5
    return np.array([3 * inertia / l_model**2, l_model, 0.05, 1e-9, 1.0])


def test_the_exact_model_on_a_no_backlash_plant_swings_up(tmp_path):
    """The closed loop end to end: the simulator's own dynamics control the plant without
    backlash from the seeded initial states, so every episode must end upright."""
    run = write_constant_run(tmp_path / "exact", PENDULUM, exact_no_backlash_theta())
    config = replace(SwingUpConfig(), backlash_deg=None, n_episodes=2, episode_s=6.0)
    result = run_controller(SwingUp(config), run)
    assert result["summary"]["success_rate"] == 1.0, [e.score for e in result["episodes"]]
    assert result["summary"]["solver_failure_rate"] == 0.0
    assert result["summary"]["solver_builds"] == 1
    # the oracle on the same run never sees the gears apart: same θ, same closed loop
    oracle = run_controller(SwingUp(config), run, oracle="oracle")
    assert_close([e.cost for e in oracle["episodes"]],
                 [e.cost for e in result["episodes"]], rtol=1e-9)


def test_the_exact_model_swings_up_on_a_coarse_grid_and_steps_are_timed_against_the_period(
        tmp_path):
    """The same closed loop on 60 graded intervals for the 3.5 s horizon (20 of 0.01 s):
    warm starts shifted along the grid, θ at the interval midpoints, planned controls
    resampled from it."""
    run = write_constant_run(tmp_path / "exact", PENDULUM, exact_no_backlash_theta())
    config = replace(SwingUpConfig(), backlash_deg=None, n_episodes=2, episode_s=6.0,
                     coarse_nodes=60)
    result = run_controller(SwingUp(config), run)
    summary, episodes = result["summary"], result["episodes"]
    assert summary["success_rate"] == 1.0, [e.score for e in episodes]
    assert summary["solver_failure_rate"] == 0.0
    steps = np.concatenate([e.solve_ms + e.inference_ms for e in episodes])
    assert summary["over_period_step_fraction"] == np.mean(steps > 10.0)
    assert summary["step_ms_p95"] == np.percentile(steps, 95)
    assert all(e.period_ms == 10.0 for e in episodes)


def test_the_qp_condensing_is_a_swing_up_setting():
    """``qp_cond_n`` reaches the QP: "auto" is ⌈N/8⌉ stages, None no condensing."""
    for setting, stages in (("auto", 4), (None, 0), (10, 10)):
        task = SwingUp(replace(TINY, qp_cond_n=setting))
        solver = build_solver(task.ocp(), options=task.solver_options())
        if solver.qp_interface != "direct":
            pytest.skip("HPIPM's direct interface is not built here (no C compiler)")
        assert solver._backend.qp.cond_n == stages
