"""The HyperMPC loop (Algorithm 1): what the predictor sees, what the MPC gets, the oracle."""

import numpy as np
import pytest
from conftest import assert_close

from hypermpc.models import PENDULUM, PENDULUM_MPC
from hypermpc.mpc import OCP, build_solver
from hypermpc.mpc.controller import HyperMPC, PredictorParameters
from hypermpc.predictors import ConstantPredictor
from hypermpc.systems.pendulum.swingup import X_REF, SwingUp, SwingUpConfig


class Recorder:
    """A parameter source that records its inputs and returns nominal θ per stage."""

    def __init__(self, n_nodes):
        self.n_nodes, self.calls = n_nodes, []

    def __call__(self, history_states, history_controls, planned):
        self.calls.append((history_states.copy(), history_controls.copy(), planned.copy()))
        return np.tile(PENDULUM.nominal, (self.n_nodes, 1))


def _controller(n_nodes=12, history=4, planned=6):
    ocp = SwingUp(SwingUpConfig(n_nodes=n_nodes)).ocp()
    source = Recorder(n_nodes)
    mpc = HyperMPC(build_solver(ocp), source, history_length=history, planned_length=planned,
                   sample_time=0.01, nu=1, plan_controls=lambda plan: plan.x[1:, 2:3])
    return mpc, source


def test_loop_feeds_history_and_shifted_plan_of_applied_torques():
    mpc, source = _controller()
    x = np.array([0.3, 0.0, 0.0])
    mpc.reset(x[:2])
    applied, states, plans = [], [], []
    for _ in range(6):
        plan, info = mpc.step(x, X_REF)
        assert info.status.success and info.theta.shape == (12, 5)
        assert info.inference_s >= 0 and info.solve_s > 0
        tau = plan.x[1, 2]
        states.append(x[:2].copy())
        applied.append(tau)
        plans.append(plan)
        mpc.observe(x[:2], [tau])
        x = np.asarray(mpc.solver.ocp.discrete_dynamics(x, plan.u[0], PENDULUM.nominal)).ravel()
    # first call: zero planned controls; pre-filled history of the initial state
    hs, hc, planned = source.calls[0]
    assert_close(planned, np.zeros((6, 1)), rtol=0)
    assert_close(hs, np.tile([0.3, 0.0], (4, 1)), rtol=0)
    # call k: the last T_o (state, applied torque) pairs, current state excluded …
    hs, hc, planned = source.calls[5]
    assert_close(hs, np.array(states[1:5]), rtol=0)
    assert_close(hc[:, 0], applied[1:5], rtol=0)
    # … and the previous plan's torques shifted by one step: τ at nodes 2 … 7 of plan 4
    assert_close(planned[:, 0], plans[4].x[2:8, 2], rtol=0)
    assert mpc.solver.n_builds == 1 and mpc.solver.n_calls == 6


def test_step_before_reset_is_an_error():
    mpc, _ = _controller()
    with pytest.raises(RuntimeError, match="reset"):
        mpc.step(np.zeros(3), X_REF)


def test_non_finite_observation_or_reset_state_is_rejected_naming_the_argument():
    mpc, source = _controller()
    with pytest.raises(ValueError, match=r"^state contains NaN or inf: \[0\.3, nan\]"):
        mpc.reset([0.3, np.nan])
    assert mpc.buffer is None
    x = np.array([0.3, 0.0, 0.0])
    mpc.reset(x[:2])
    plan, _ = mpc.step(x, X_REF)
    with pytest.raises(ValueError, match=r"^state contains NaN or inf: \[nan, 0\.0\]"):
        mpc.observe([np.nan, 0.0], [plan.x[1, 2]])
    with pytest.raises(ValueError, match=r"^control contains NaN or inf: \[nan\]"):
        mpc.observe(x[:2], [np.nan])
    # the rejected samples never reached the history the predictor sees
    _, info = mpc.step(x, X_REF)
    assert info.status.success
    assert_close(source.calls[-1][0], np.tile([0.3, 0.0], (4, 1)), rtol=0)
    assert_close(source.calls[-1][1], np.zeros((4, 1)), rtol=0)


def test_constant_ocp_is_rejected():
    ocp = OCP(PENDULUM_MPC, 5, 0.01, stage_cost=lambda x, u, r: 0 * x[0],
              terminal_cost=lambda x, r: 0 * x[0], stage_parameters=False)
    with pytest.raises(ValueError, match="stage_parameters=True"):
        HyperMPC(build_solver(ocp), Recorder(5), history_length=2, planned_length=2,
                 sample_time=0.01, nu=1)


def test_predictor_parameters_return_theta_const_past_the_trained_horizon():
    theta = np.array([1.2, 0.8, 0.1, 0.01, 0.9])
    source = PredictorParameters(ConstantPredictor(PENDULUM, theta), n_nodes=30, dt=0.02,
                                 sample_time=0.01, horizon=20)
    out = source(np.zeros((5, 2)), np.zeros((5, 1)), np.zeros((20, 1)))
    assert out.shape == (30, 5) and out.dtype == np.float64
    assert_close(out, np.tile(theta, (30, 1)), rtol=1e-6)


def test_predictor_parameters_sample_a_non_uniform_grid_at_its_interval_midpoints(monkeypatch):
    import hypermpc.predictors.inference as inference

    seen = {}

    def capture(predictor, times, t_max):
        seen["times"], seen["t_max"] = np.asarray(times), t_max
        return lambda *args: np.zeros((len(times), 5))

    monkeypatch.setattr(inference, "parameter_trajectory_fn", capture)
    constant = ConstantPredictor(PENDULUM, PENDULUM.nominal)
    PredictorParameters(constant, n_nodes=4, dt=np.array([0.01, 0.01, 0.02, 0.04]),
                        sample_time=0.01, horizon=20)
    assert_close(seen["times"], [0.005, 0.015, 0.03, 0.06], rtol=0, atol=1e-15)
    assert seen["t_max"] == pytest.approx(0.19)
    PredictorParameters(constant, n_nodes=3, dt=np.full(3, 0.02), sample_time=0.01, horizon=20)
    assert_close(seen["times"], (np.arange(3) + 0.5) * 0.02, rtol=0, atol=0)  # as one step
    with pytest.raises(ValueError, match="interval lengths"):
        PredictorParameters(constant, n_nodes=3, dt=np.ones(2), sample_time=0.01, horizon=20)


def test_a_predictors_theta_outside_the_declared_range_is_solved_with_and_flagged():
    # HyperDynamics adds an unbounded output to θ_base (the paper's definition), so it can
    # predict a negative Coulomb friction: the controller solves with it and says so, while
    # the same θ passed to the solver directly is a caller's mistake.
    mpc, source = _controller()
    x = np.array([0.3, 0.0, 0.0])
    mpc.reset(x[:2])
    plan, info = mpc.step(x, X_REF)
    assert not info.theta_out_of_range
    negative = np.tile(PENDULUM.nominal * np.array([1.0, 1, 1, -2.0, 1]), (12, 1))
    mpc.parameters = lambda *args: negative
    plan, info = mpc.step(x, X_REF)
    assert info.status.success and info.theta_out_of_range
    with pytest.raises(ValueError, match="parameter 'f' of model 'pendulum_mpc' is declared "
                                         "positive, got -0.002 at stage 0"):
        mpc.solver.solve(x, negative, X_REF)


def test_the_first_steps_planned_controls_hold_the_last_control_or_follow_the_guess():
    from hypermpc.mpc.solver import Plan

    mpc, source = _controller(n_nodes=12, planned=6)
    mpc.reset([0.3, 0.0], [0.4])  # the system was held at 0.4 N m before the episode
    mpc.step(np.array([0.3, 0.0, 0.4]), X_REF)
    assert_close(source.calls[-1][2], np.full((6, 1), 0.4))  # held, not zeros
    guessed = np.linspace(0.0, 1.2, 13)  # the guess ramps the torque state

    def guess(x0):
        x = np.tile(x0, (13, 1))
        x[:, 2] = guessed
        return Plan(x, np.zeros((12, 1)))

    mpc.initial_guess = guess
    mpc.reset([0.3, 0.0], [0.4])
    mpc.step(np.array([0.3, 0.0, 0.0]), X_REF)
    # the guess's torque applied from each node (plan.x[1:, 2]) at the first six samples
    assert_close(source.calls[-1][2][:, 0], guessed[1:7])
