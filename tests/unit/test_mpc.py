"""MPC layer: LQR optimality, convergence to IPOPT, stage-wise parameters, build once, failures."""

import casadi as ca
import numpy as np
import pytest
from conftest import assert_close

from hypermpc.integrate import rk4_step
from hypermpc.models import PENDULUM_MPC, DynamicsModel, Parameter, Variable
from hypermpc.mpc import OCP, MPCSolveError, Plan, build_solver
from hypermpc.mpc._backends import kkt_residual


def _double_integrator(ops, x, u, theta):
    return ops.stack([x[1], u[0] / theta[0]])


DOUBLE_INTEGRATOR = DynamicsModel(
    name="double_integrator",
    states=(Variable("p", "m"), Variable("v", "m/s")),
    controls=(Variable("F", "N"),),
    parameters=(Parameter("m", "kg", 2.0, positive=True),),
    dynamics=_double_integrator,
)

Q_LQ, R_LQ, QF_LQ = np.diag([1.0, 0.5]), np.array([[0.1]]), np.diag([5.0, 2.0])


def _lq_ocp(n_nodes=20, dt=0.1, **bounds):
    return OCP(DOUBLE_INTEGRATOR, n_nodes, dt,
               stage_cost=lambda x, u, r: ca.bilin(Q_LQ, x - r, x - r) + ca.bilin(R_LQ, u, u),
               terminal_cost=lambda x, r: ca.bilin(QF_LQ, x - r, x - r), **bounds)


def _rk4_matrices(mass, dt):
    """A_d, B_d of the RK4 step of ẋ = [v, F/m], from the step applied to unit vectors."""

    def f(x, u, th):  # written independently of the model definition on purpose
        return np.array([x[1], u[0] / th[0]])

    th = np.array([mass])
    zero_x, zero_u = np.zeros(2), np.zeros(1)
    a = np.column_stack([rk4_step(f, e, zero_u, th, th, th, dt) for e in np.eye(2)])
    b = rk4_step(f, zero_x, np.ones(1), th, th, th, dt)[:, None]
    return a, b


def _riccati_controls(x0, masses, dt):
    """Optimal controls of the time-varying LQ problem by the backward Riccati recursion."""
    mats = [_rk4_matrices(m, dt) for m in masses]
    p = QF_LQ
    gains = []
    for a, b in reversed(mats):
        k = np.linalg.solve(R_LQ + b.T @ p @ b, b.T @ p @ a)
        p = Q_LQ + a.T @ p @ (a - b @ k)
        gains.append(k)
    x, controls = np.asarray(x0, float), []
    for (a, b), k in zip(mats, reversed(gains), strict=True):
        u = -k @ x
        controls.append(u)
        x = a @ x + b @ u
    return np.array(controls)


@pytest.mark.parametrize("stagewise", [False, True])
@pytest.mark.parametrize("method", ["rti", "ipopt"])
def test_lq_problem_matches_discrete_riccati(method, stagewise):
    n, dt = 20, 0.1
    masses = np.linspace(1.5, 3.0, n) if stagewise else np.full(n, 2.0)
    ocp = _lq_ocp(n, dt)
    options = {"ipopt_options": {"tol": 1e-12}} if method == "ipopt" else {}
    solver = build_solver(ocp, method, **options)
    x0 = np.array([1.0, -0.5])
    theta = masses[:, None] if stagewise else masses[:1]
    plan, status = solver.solve(x0, theta, np.zeros(2))
    assert status.success, status
    expected = _riccati_controls(x0, masses, dt)
    # One Gauss-Newton step from a cold start is exact for a linear-quadratic problem.
    assert_close(plan.u[0], expected[0], atol=1e-6, rtol=0, what="first control")
    assert_close(plan.u, expected, atol=1e-6, rtol=0, what="all controls")
    assert_close(plan.x[0], x0, atol=1e-9, rtol=0)


def _pendulum_ocp(n_nodes=30, **kwargs):
    q = np.diag([1.0, 0.1, 0.001])
    return OCP(PENDULUM_MPC, n_nodes, 0.01,
               stage_cost=lambda x, u, r: ca.bilin(q, x - r, x - r) + 1e-4 * ca.sumsqr(u),
               terminal_cost=lambda x, r: 10 * ca.bilin(q, x - r, x - r),
               x_lower=[-np.inf, -np.inf, -1.0], x_upper=[np.inf, np.inf, 1.0], **kwargs)


X_REF_UP = np.array([np.pi, 0.0, 0.0])


def test_iterated_real_time_solver_converges_to_ipopt():
    ocp = _pendulum_ocp()
    x0 = np.array([0.2, 0.5, 0.0])
    theta = PENDULUM_MPC.nominal
    reference, status = build_solver(ocp, "ipopt", ipopt_options={"tol": 1e-10}).solve(
        x0, theta, X_REF_UP)
    assert status.success, status
    assert np.abs(reference.x[1:, 2]).max() > 0.999  # the torque bound is active
    rti = build_solver(ocp, "rti")
    plan = None
    for _ in range(20):
        plan, status = rti.solve(x0, theta, X_REF_UP, warm_start=plan)
        assert status.success, status
    assert_close(plan.x, reference.x, atol=1e-4, rtol=0)
    assert_close(plan.u, reference.u, atol=1e-4 * np.abs(reference.u).max(), rtol=0)
    sqp_plan, sqp_status = build_solver(ocp, "sqp").solve(x0, theta, X_REF_UP)
    assert sqp_status.success and 1 < sqp_status.iterations < 50, sqp_status
    assert_close(sqp_plan.x, reference.x, atol=1e-6, rtol=0)


def test_stage_parameter_acts_on_its_interval_only():
    n, k = 30, 12
    ocp = _pendulum_ocp(n)
    theta = np.tile(PENDULUM_MPC.nominal, (n, 1))
    changed = theta.copy()
    changed[k, PENDULUM_MPC.parameter_index("gr")] = 0.5
    rng = np.random.default_rng(0)
    controls = rng.uniform(-50, 50, (n, 1))
    x0 = np.array([0.3, 1.0, 0.5])
    base, moved = ocp.simulate(x0, controls, theta), ocp.simulate(x0, controls, changed)
    assert_close(moved[:k + 1], base[:k + 1], rtol=0, atol=0, what="nodes up to k")
    assert np.all(np.abs(moved[k + 1:] - base[k + 1:]).max(axis=1) > 1e-8)

    solver = build_solver(ocp, "sqp")
    plan_base, status_base = solver.solve(x0, theta, X_REF_UP)
    plan_moved, status_moved = solver.solve(x0, changed, X_REF_UP)
    assert status_base.success and status_moved.success
    assert np.abs(plan_moved.x - plan_base.x).max() > 1e-4  # the optimiser uses θ_k
    # Each plan is consistent with the shooting dynamics of its own θ.
    assert_close(plan_moved.x, ocp.simulate(x0, plan_moved.u, changed), atol=1e-8, rtol=0)


@pytest.mark.parametrize("method", ["rti", "ipopt"])
def test_solver_is_built_once(method, rng):
    ocp = _pendulum_ocp(20)
    solver = build_solver(ocp, method)
    for i in range(12):
        theta = PENDULUM_MPC.nominal * rng.uniform(0.8, 1.2, (20, 5))
        x_ref = X_REF_UP + rng.normal(scale=0.1, size=(21, 3)) * (i % 2)
        _, status = solver.solve(rng.uniform([-1, -1, -0.5], [1, 1, 0.5]), theta, x_ref)
        assert status.success, status
    assert solver.n_builds == 1
    assert solver.n_calls == 12 and solver.n_failures == 0


def test_solve_rejects_bad_inputs_with_the_argument_name():
    solver = build_solver(_lq_ocp(5))
    with pytest.raises(ValueError, match="theta"):
        solver.solve([0.0, 0.0], np.ones((4, 1)), [0.0, 0.0])
    with pytest.raises(ValueError, match="x_ref"):
        solver.solve([0.0, 0.0], [1.0], np.zeros((5, 2)))
    with pytest.raises(ValueError, match="x0"):
        solver.solve([0.0, np.nan], [1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="u_lower"):
        _lq_ocp(5, u_lower=[2.0], u_upper=[1.0])
    with pytest.raises(TypeError, match="unknown option"):
        build_solver(_lq_ocp(5), "rti", tol=1e-3)


@pytest.mark.parametrize("method", ["rti", "sqp", "ipopt"])
def test_infeasible_problem_is_reported_and_falls_back_to_the_warm_start(method):
    # |v| <= 1 from node 1 on, |F| <= 1: from v0 = 5 the speed cannot drop below 4.9 in dt.
    ocp = _lq_ocp(10, u_lower=[-1.0], u_upper=[1.0], x_lower=[-10.0, -1.0],
                  x_upper=[10.0, 1.0])
    solver = build_solver(ocp, method)
    previous, status = solver.solve([0.0, 0.5], [2.0], [1.0, 0.0])
    assert status.success, status
    plan, status = solver.solve([0.0, 5.0], [2.0], [1.0, 0.0])
    assert not status.success and status.status != "success", status
    assert status.message
    assert_close(plan.x, previous.shifted().x, rtol=0, atol=0)
    assert_close(plan.u, previous.shifted().u, rtol=0, atol=0)
    assert solver.n_calls == 2 and solver.n_failures == 1

    warm = Plan(np.zeros((11, 2)), np.zeros((10, 1)))
    plan, status = solver.solve([0.0, 5.0], [2.0], [1.0, 0.0], warm_start=warm)
    assert not status.success and plan is warm

    strict = build_solver(ocp, method, raise_on_failure=True)
    with pytest.raises(MPCSolveError) as info:
        strict.solve([0.0, 5.0], [2.0], [1.0, 0.0])
    assert not info.value.status.success


@pytest.mark.parametrize("method", ["rti", "ipopt"])
def test_non_finite_model_is_a_failure(method):
    solver = build_solver(_lq_ocp(5), method)
    warm = Plan(np.zeros((6, 2)), np.zeros((5, 1)))
    plan, status = solver.solve([0.0, 1.0], [0.0], [0.0, 0.0], warm_start=warm)  # m = 0
    assert not status.success and plan is warm, status


@pytest.mark.parametrize("method", ["rti", "ipopt"])
def test_non_finite_warm_start_is_replaced_by_the_cold_start(method):
    solver = build_solver(_lq_ocp(5), method)
    x0, theta, ref = [1.0, -0.5], [2.0], [0.0, 0.0]
    bad_x = np.zeros((6, 2))
    bad_x[3, 1] = np.nan
    for warm in (Plan(bad_x, np.zeros((5, 1))), Plan(np.zeros((6, 2)), np.full((5, 1), np.inf))):
        plan, status = solver.solve(x0, theta, ref, warm_start=warm)
        assert status.success and status.cold_start, status
        assert "cold start" in status.message
        assert np.isfinite(plan.x).all() and np.isfinite(plan.u).all()
    # the previous plan is finite, so the next real-time step warm-starts from it
    plan, status = solver.solve(x0, theta, ref)
    assert status.success and not status.cold_start, status
    expected, _ = build_solver(_lq_ocp(5), method).solve(x0, theta, ref)
    assert_close(plan.u, expected.u, atol=1e-6, rtol=0)


@pytest.mark.parametrize("method", ["rti", "ipopt"])
def test_failed_solve_from_a_non_finite_warm_start_returns_a_finite_plan(method):
    solver = build_solver(_lq_ocp(5), method)
    warm = Plan(np.full((6, 2), np.nan), np.zeros((5, 1)))
    plan, status = solver.solve([0.0, 1.0], [0.0], [0.0, 0.0], warm_start=warm)  # m = 0
    assert not status.success and status.cold_start, status
    assert np.isfinite(plan.x).all() and np.isfinite(plan.u).all()
    assert solver.last_plan is plan
    _, status = solver.solve([0.0, 1.0], [2.0], [0.0, 0.0])  # a valid θ recovers at once
    assert status.success and not status.cold_start, status


def test_sqp_iteration_limit_is_a_failure():
    solver = build_solver(_pendulum_ocp(), "sqp", max_iter=2)
    _, status = solver.solve([0.2, 0.5, 0.0], PENDULUM_MPC.nominal, X_REF_UP)
    assert not status.success and status.status == "iteration_limit", status
    assert status.iterations == 2


def test_plan_shift_repeats_the_last_node():
    plan = Plan(np.arange(8.0).reshape(4, 2), np.arange(3.0).reshape(3, 1))
    shifted = plan.shifted()
    assert_close(shifted.x, [[2, 3], [4, 5], [6, 7], [6, 7]], rtol=0)
    assert_close(shifted.u, [[1], [2], [2]], rtol=0)


def test_kkt_residual_of_a_one_dimensional_qp():
    # min ½x² − 2x s.t. 0 ≤ x ≤ 1: x* = 1 on the upper bound with λ_x = 1 (x + g + λ = 0).
    data = dict(h=ca.DM([[1.0]]), g=[-2.0], a=ca.DM.zeros(0, 1), lba=ca.DM.zeros(0, 1),
                uba=ca.DM.zeros(0, 1), lbx=[0.0], ubx=[1.0])
    assert kkt_residual(**data, x=[1.0], lam_a=ca.DM.zeros(0, 1), lam_x=[1.0]) < 1e-15
    # a wrong multiplier breaks stationarity: |1 − 2 + 0| / max(1, |g|) = 0.5
    assert kkt_residual(**data, x=[1.0], lam_a=ca.DM.zeros(0, 1), lam_x=[0.0]) == 0.5
    # interior point with a bound multiplier: stationarity holds, complementarity does not
    assert kkt_residual(**data, x=[0.5], lam_a=ca.DM.zeros(0, 1), lam_x=[1.5]) == 0.75
    # bound violation over max(1, |finite bounds|)
    assert kkt_residual(**data, x=[1.25], lam_a=ca.DM.zeros(0, 1), lam_x=[0.75]) == 0.25
    # the same problem with the bound as a general constraint 0 ≤ x ≤ 1 (a = [1])
    general = dict(h=ca.DM([[1.0]]), g=[-2.0], a=ca.DM([[1.0]]), lba=[0.0], uba=[1.0],
                   lbx=[-np.inf], ubx=[np.inf])
    assert kkt_residual(**general, x=[1.0], lam_a=[1.0], lam_x=[0.0]) < 1e-15
    assert kkt_residual(**general, x=[0.5], lam_a=[1.5], lam_x=[0.0]) == 0.75
    assert kkt_residual(**general, x=[1.25], lam_a=[0.75], lam_x=[0.0]) == 0.25


def _swing_qps(qp_options=None, steps=40):
    """KKT residuals of the QPs of a closed-loop real-time swing-up (torque bound active)."""
    ocp = OCP(PENDULUM_MPC, 150, 0.02,
              stage_cost=lambda x, u, r: 0.02 * (ca.bilin(np.diag([1.0, 0.1, 0.001]), x - r,
                                                          x - r) + 1e-8 * ca.sumsqr(u)),
              terminal_cost=lambda x, r: 10 * ca.bilin(np.diag([1.0, 0.1, 0.001]), x - r, x - r),
              x_lower=[-np.inf, -np.inf, -1.0], x_upper=[np.inf, np.inf, 1.0])
    options = {} if qp_options is None else {"qp_options": qp_options}
    solver = build_solver(ocp, "rti", qp_interface="casadi", **options)  # its own QP object
    qp = solver._backend.qp  # the CasADi interface's QP: its linearisation and conic
    x, theta, residuals = np.array([0.3, 0.0, 0.0]), PENDULUM_MPC.nominal, []
    for _ in range(steps):
        w = solver._pack(solver.last_plan.shifted() if solver.last_plan else solver.cold_start(x))
        z = np.concatenate([w, x, solver._theta_vector(theta), solver._x_ref_vector(X_REF_UP)])
        h, g, a, lba, uba, lower, upper, _ = qp.linearisation(z)
        plan, status = solver.solve(x, theta, X_REF_UP)
        sol = qp.qp(h=h, g=g, a=a, lba=lba, uba=uba, lbx=lower, ubx=upper)
        residuals.append(kkt_residual(h, g, a, lba, uba, lower, upper, sol["x"], sol["lam_a"],
                                       sol["lam_x"], qp.inf))
        x = plan.x[1]
    return np.array(residuals)


def test_default_qp_settings_solve_the_swing_up_qps():
    # Regression: HPIPM's speed_abs mode (our old default) checks only complementarity and
    # declared success on swing-up QPs whose stationarity residual was far from zero.
    assert _swing_qps().max() < 1e-6
    hpipm = {"inf": 1e6, "hpipm": {"mode": "speed_abs", "res_m_max": 1e-10, "iter_max": 30}}
    assert _swing_qps(hpipm).max() > 1e-3


def test_unconverged_qp_step_is_a_failure_unless_accepted():
    ocp = _pendulum_ocp()
    x0, theta = np.array([0.2, 0.5, 0.0]), PENDULUM_MPC.nominal
    two_iterations = {"inf": 1e6, "hpipm": {"mode": "balance", "iter_max": 2}}
    _, status = build_solver(ocp, "rti", qp_options=two_iterations, qp_retry=False).solve(
        x0, theta, X_REF_UP)
    assert not status.success and "KKT residual" in status.message, status
    assert status.inexact_qp == 0 and status.qp_retries == 0
    residual = status.kkt_residual
    loose = build_solver(ocp, "rti", qp_options=two_iterations, qp_accept_tol=2 * residual,
                         qp_retry=False)
    plan, status = loose.solve(x0, theta, X_REF_UP)
    assert status.success and status.inexact_qp == 1, status
    assert np.isfinite(plan.x).all()
    # the default retry (robust mode, 100 iterations) solves the QP the first attempt left
    retried, status = build_solver(ocp, "rti", qp_options=two_iterations).solve(
        x0, theta, X_REF_UP)
    assert status.success and status.qp_retries == 1 and status.inexact_qp == 0, status
    exact, _ = build_solver(ocp, "rti").solve(x0, theta, X_REF_UP)
    assert_close(retried.x, exact.x, atol=1e-6, rtol=0)
    # a retry that cannot converge either leaves the call failed
    hopeless = {"hpipm": {"iter_max": 1}}
    _, status = build_solver(ocp, "rti", qp_options=two_iterations, qp_retry=hopeless).solve(
        x0, theta, X_REF_UP)
    assert not status.success and status.qp_retries == 1 and "retry" in status.message, status
    with pytest.raises(ValueError, match="qp_accept_tol"):
        build_solver(ocp, "rti", qp_accept_tol=-1.0)
    with pytest.raises(TypeError, match="qp_retry"):
        build_solver(ocp, "rti", qp_retry="robust")


def _speed_limited(n_nodes=10, **soft):
    # |v| <= 1 with |F| <= 1 and m = 2: v drops at most 0.05 per interval of 0.1 s.
    return _lq_ocp(n_nodes, u_lower=[-1.0], u_upper=[1.0], x_lower=[-10.0, -1.0],
                   x_upper=[10.0, 1.0], **soft)


@pytest.mark.parametrize("method", ["sqp", "ipopt"])
def test_soft_state_bound_makes_an_infeasible_start_solvable(method):
    # From v0 = 1.3 the hard speed bound cannot hold at nodes 1 … 5; node 10 can reach 0.8.
    x0, theta, ref = [0.0, 1.3], [2.0], [1.0, 0.0]
    _, status = build_solver(_speed_limited(), method).solve(x0, theta, ref)
    assert not status.success, status
    soft = _speed_limited(soft_states=(1,), soft_l1=10.0, soft_l2=10.0)
    plan, status = build_solver(soft, method).solve(x0, theta, ref)
    assert status.success, status
    assert plan.u.shape == (10, 1)  # the slacks stay inside the solver
    assert_close(plan.u[:5], -1.0, atol=1e-6, rtol=0, what="full braking while violated")
    assert_close(plan.x[1:6, 1], 1.3 - 0.05 * np.arange(1, 6), atol=1e-6, rtol=0)
    assert plan.x[-1, 1] <= 1.0 + 1e-8  # the terminal node keeps the hard bound
    reference, _ = build_solver(soft, "ipopt", ipopt_options={"tol": 1e-10}).solve(
        x0, theta, ref)
    assert_close(plan.x, reference.x, atol=1e-5, rtol=0)
    # soft_from_node = 3: nodes 1 and 2 stay hard, so the start is infeasible again
    late = _speed_limited(soft_states=(1,), soft_l1=10.0, soft_l2=10.0, soft_from_node=3)
    _, status = build_solver(late, method).solve(x0, theta, ref)
    assert not status.success, status


def test_soft_state_bound_is_exact_when_the_hard_problem_is_feasible():
    x0, theta, ref = [0.0, 0.5], [2.0], [3.0, 0.0]  # the speed bound becomes active
    hard, status = build_solver(_speed_limited(20), "sqp").solve(x0, theta, ref)
    assert status.success and np.abs(hard.x[:, 1]).max() > 1.0 - 1e-6, status
    soft = _speed_limited(20, soft_states=(1,), soft_l1=100.0, soft_l2=1.0)
    plan, status = build_solver(soft, "sqp").solve(x0, theta, ref)
    assert status.success, status
    assert_close(plan.x, hard.x, atol=1e-6, rtol=0)
    assert_close(plan.u, hard.u, atol=1e-6, rtol=0)
    # a too small linear weight trades a violation for cost: the bound is exceeded
    cheap = _speed_limited(20, soft_states=(1,), soft_l1=0.0, soft_l2=1e-2)
    plan, _ = build_solver(cheap, "sqp").solve(x0, theta, ref)
    assert plan.x[1:-1, 1].max() > 1.0 + 1e-3


def test_soft_state_bound_options_are_checked():
    with pytest.raises(ValueError, match="soft_states"):
        _lq_ocp(5, soft_states=(1,))  # no bound on v to soften
    with pytest.raises(ValueError, match="soft_states"):
        _speed_limited(soft_states=(1, 1))
    with pytest.raises(ValueError, match="soft_states"):
        _speed_limited(soft_states=(2,))
    with pytest.raises(ValueError, match="soft_l2"):
        _speed_limited(soft_states=(1,), soft_l2=0.0)
    with pytest.raises(ValueError, match="soft_from_node"):
        _speed_limited(soft_states=(1,), soft_from_node=0)


def test_a_qp_over_its_budget_gives_its_iterate_and_counts_as_failed():
    ocp = _pendulum_ocp()
    x0, theta = np.array([0.2, 0.5, 0.0]), PENDULUM_MPC.nominal
    solver = build_solver(ocp, "rti", qp_budget=2)
    cold = solver.cold_start(x0)
    plan, status = solver.solve(x0, theta, X_REF_UP)
    assert status.status == "over_budget" and not status.success, status
    assert "budget of 2 iterations" in status.message and status.qp_retries == 0
    assert solver.n_failures == 1
    # the plan is the QP's iterate after two iterations, not the warm start
    assert np.abs(plan.u - cold.u).max() > 1.0 and np.isfinite(plan.x).all()
    # an interior-point iterate is only near its constraints (here x_0 = x0)
    assert_close(plan.x[0], x0, atol=1e-3, rtol=0)
    # a budget the QP fits in changes nothing
    roomy, status = build_solver(ocp, "rti", qp_budget=50).solve(x0, theta, X_REF_UP)
    exact, _ = build_solver(ocp, "rti").solve(x0, theta, X_REF_UP)
    assert status.success, status
    assert_close(roomy.x, exact.x, rtol=0, atol=0)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="qp_budget"):
            build_solver(ocp, "rti", qp_budget=bad)
