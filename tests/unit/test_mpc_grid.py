"""Non-uniform shooting grids: the grid, RK4 per interval, warm-start shift, resampling."""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from conftest import assert_close
from test_mpc import DOUBLE_INTEGRATOR, Q_LQ, QF_LQ, R_LQ, _rk4_matrices

from hypermpc.models import PENDULUM_MPC
from hypermpc.mpc import OCP, Plan, build_solver, graded_intervals, planned_controls
from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig, _stage_cost

Q_PEND = np.diag([1.0, 0.1, 0.001])
X_UP = np.array([np.pi, 0.0, 0.0])


def test_graded_intervals_start_fine_grow_and_cover_the_horizon():
    h = graded_intervals(0.01, 3.5, 60, 20)
    assert h.shape == (60,)
    assert_close(h[:20], np.full(20, 0.01), rtol=0, atol=0)
    assert np.all(np.diff(h[19:]) > 0) and h[20] > 0.01
    assert h.sum() == pytest.approx(3.5, rel=1e-12)
    assert_close(graded_intervals(0.01, 0.5, 50, 10), np.full(50, 0.01), rtol=0, atol=0)
    with pytest.raises(ValueError, match="shorter than"):
        graded_intervals(0.01, 0.3, 50, 10)
    with pytest.raises(ValueError, match="n_fine"):
        graded_intervals(0.01, 3.5, 60, 0)


def test_ocp_checks_the_interval_lengths():
    cost = dict(stage_cost=lambda x, u, r: ca.sumsqr(x - r),
                terminal_cost=lambda x, r: ca.sumsqr(x - r))
    with pytest.raises(ValueError, match="n_nodes = 4 interval lengths"):
        OCP(DOUBLE_INTEGRATOR, 4, [0.1, 0.2], **cost)
    with pytest.raises(ValueError, match="positive and finite"):
        OCP(DOUBLE_INTEGRATOR, 2, [0.1, -0.2], **cost)
    ocp = OCP(DOUBLE_INTEGRATOR, 3, [0.1, 0.2, 0.3], **cost)
    assert not ocp.uniform and ocp.horizon == pytest.approx(0.6)
    assert_close(ocp.node_times, [0.0, 0.1, 0.3, 0.6], rtol=0, atol=1e-15)


def _pendulum(intervals, n_nodes=None, **kwargs):
    steps = np.atleast_1d(intervals)
    return OCP(PENDULUM_MPC, n_nodes or steps.size, intervals, cost_per_second=True,
               stage_cost=lambda x, u, r: ca.bilin(Q_PEND, x - r, x - r) + 1e-6 * ca.sumsqr(u),
               terminal_cost=lambda x, r: 10 * ca.bilin(Q_PEND, x - r, x - r),
               x_lower=[-np.inf, -np.inf, -1.0], x_upper=[np.inf, np.inf, 1.0], **kwargs)


def test_a_uniform_sequence_is_the_single_step_ocp():
    x0, theta = np.array([0.4, 0.0, 0.0]), PENDULUM_MPC.nominal
    single = build_solver(_pendulum(0.01, n_nodes=40))
    sequence = build_solver(_pendulum(np.full(40, 0.01)))
    for _ in range(3):  # warm-started steps: the shift is the same too
        a, status_a = single.solve(x0, theta, X_UP)
        b, status_b = sequence.solve(x0, theta, X_UP)
        assert status_a.success and status_b.success
        assert_close(b.x, a.x, rtol=0, atol=0)
        assert_close(b.u, a.u, rtol=0, atol=0)
        x0 = a.x[1]


def test_non_uniform_lq_problem_matches_the_time_varying_riccati_solution():
    """RK4 per interval with its own length: the time-varying LQR of those steps."""
    h = np.array([0.05, 0.05, 0.1, 0.1, 0.2, 0.3, 0.4])
    masses = np.linspace(1.5, 3.0, h.size)
    ocp = OCP(DOUBLE_INTEGRATOR, h.size, h,
              stage_cost=lambda x, u, r: ca.bilin(Q_LQ, x - r, x - r) + ca.bilin(R_LQ, u, u),
              terminal_cost=lambda x, r: ca.bilin(QF_LQ, x - r, x - r))
    x0 = np.array([1.0, -0.5])
    for method in ("rti", "ipopt"):
        options = {"ipopt_options": {"tol": 1e-12}} if method == "ipopt" else {}
        plan, status = build_solver(ocp, method, **options).solve(x0, masses[:, None],
                                                                  np.zeros(2))
        assert status.success, status
        mats = [_rk4_matrices(m, dt) for m, dt in zip(masses, h, strict=True)]
        p, gains = QF_LQ, []
        for a, b in reversed(mats):
            k = np.linalg.solve(R_LQ + b.T @ p @ b, b.T @ p @ a)
            p = Q_LQ + a.T @ p @ (a - b @ k)
            gains.append(k)
        x, expected = x0, []
        for (a, b), k in zip(mats, reversed(gains), strict=True):
            expected.append(-k @ x)
            x = a @ x + b @ expected[-1]
        assert_close(plan.u, np.array(expected), atol=1e-6, rtol=0, what=method)
        assert_close(plan.x, ocp.simulate(x0, plan.u, masses[:, None]), atol=1e-9, rtol=0)


def test_the_first_control_converges_to_the_fine_grid_solution_as_the_grid_is_refined():
    """Converged solutions (IPOPT) of the same 0.8 s horizon: the first control of a graded
    grid approaches that of 80 intervals of 0.01 s as the grid gets finer (the torque bound
    inactive, so the first control is not pinned by it)."""
    x0, theta, horizon = np.array([np.pi - 0.1, 0.2, 0.0]), PENDULUM_MPC.nominal, 0.8
    options = {"ipopt_options": {"tol": 1e-10}}
    fine, status = build_solver(_pendulum(0.01, n_nodes=80), "ipopt", **options).solve(
        x0, theta, X_UP)
    assert status.success and np.abs(fine.x[:, 2]).max() < 0.95, status
    errors = []
    for n_nodes in (10, 20, 40, 70):
        ocp = _pendulum(graded_intervals(0.01, horizon, n_nodes, 5))
        plan, status = build_solver(ocp, "ipopt", **options).solve(x0, theta, X_UP)
        assert status.success, status
        errors.append(abs(plan.u[0, 0] - fine.u[0, 0]) / abs(fine.u[0, 0]))
    assert all(a > 2 * b for a, b in zip(errors, errors[1:], strict=False)), errors
    assert errors[-1] < 0.005, errors


def test_shift_moves_a_plan_by_the_first_interval_on_any_grid():
    ocp = _pendulum([0.01, 0.01, 0.03, 0.05])
    t = ocp.node_times  # 0, .01, .02, .05, .10
    plan = Plan(np.stack([1 + 2 * t, -t, 3 * t], axis=-1), np.array([[1.0], [2.0], [3.0], [4.0]]))
    shifted = ocp.shift(plan)
    later = np.minimum(t + 0.01, t[-1])
    assert_close(shifted.x, np.stack([1 + 2 * later, -later, 3 * later], axis=-1), rtol=0,
                 atol=1e-12)
    # interval k starts at t_k + 0.01: within the plan's intervals 1, 2, 2 and 3
    assert_close(shifted.u[:, 0], [2.0, 3.0, 3.0, 4.0], rtol=0, atol=0)
    uniform = _pendulum(0.01, n_nodes=4)
    assert_close(uniform.shift(plan).x, plan.shifted().x, rtol=0, atol=0)


def test_planned_controls_resample_a_non_uniform_plan():
    plan = np.array([[0.0], [1.0], [2.0], [4.0]])
    uniform = planned_controls(plan, 0.01, 5, 0.01)
    assert_close(planned_controls(plan, np.full(4, 0.01), 5, 0.01), uniform, rtol=0, atol=0)
    # rows at t = 0, .01, .02, .04: after the first interval, at .01 + j·.01
    out = planned_controls(plan, np.array([0.01, 0.01, 0.02, 0.04]), 5, 0.01)
    assert_close(out[:, 0], [1.0, 2.0, 3.0, 4.0, 4.0], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="interval lengths"):
        planned_controls(plan, np.array([0.01, 0.02]), 5, 0.01)


def test_swing_up_on_a_coarse_grid_keeps_the_horizon_and_the_uniform_ocp_is_unchanged():
    config = SwingUpConfig(n_nodes=350)
    coarse = SwingUp(replace(config, coarse_nodes=60)).ocp()
    assert coarse.n_nodes == 60 and coarse.horizon == pytest.approx(3.5)
    assert_close(coarse.intervals[:20], np.full(20, 0.01), rtol=0, atol=0)
    # the uniform swing-up OCP is the one written with the dt weight in the cost
    small = replace(config, n_nodes=40)
    task_ocp = SwingUp(small).ocp()
    by_hand = OCP(PENDULUM_MPC, 40, 0.01,
                  stage_cost=lambda x, u, r: 0.01 * _stage_cost(small, x, u, r),
                  terminal_cost=task_ocp.terminal_cost, x_lower=task_ocp.x_lower,
                  x_upper=task_ocp.x_upper, soft_states=(2,), soft_l1=100.0, soft_l2=100.0,
                  soft_from_node=2)
    x0, theta = np.array([0.5, 0.2, 0.0]), PENDULUM_MPC.nominal
    a, _ = build_solver(task_ocp).solve(x0, theta, X_UP)
    b, _ = build_solver(by_hand).solve(x0, theta, X_UP)
    assert_close(a.x, b.x, rtol=0, atol=0)
