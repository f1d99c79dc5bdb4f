"""The least-squares stage terms (Gauss–Newton Hessian) and the fixed step length."""

import casadi as ca
import numpy as np
import pytest
from test_mpc import DOUBLE_INTEGRATOR, Q_LQ, QF_LQ, R_LQ

from hypermpc.errors import ConfigError
from hypermpc.mpc import OCP, build_solver
from hypermpc.mpc.options import options_for

X0, MASS = np.array([1.0, -0.5]), np.array([2.0])


def _ocp(residual: bool, **kw) -> OCP:
    """The LQ problem with its control cost as a stage cost or as a least-squares term."""
    r_lq = float(R_LQ[0, 0])
    if residual:
        return OCP(DOUBLE_INTEGRATOR, 20, 0.1,
                   stage_cost=lambda x, u, r: ca.bilin(Q_LQ, x - r, x - r),
                   stage_residual=lambda x, u, r: np.sqrt(r_lq) * u,
                   terminal_cost=lambda x, r: ca.bilin(QF_LQ, x - r, x - r), **kw)
    return OCP(DOUBLE_INTEGRATOR, 20, 0.1,
               stage_cost=lambda x, u, r: ca.bilin(Q_LQ, x - r, x - r) + r_lq * u * u,
               terminal_cost=lambda x, r: ca.bilin(QF_LQ, x - r, x - r), **kw)


@pytest.mark.parametrize("method", ["rti", "ipopt"])
def test_a_linear_least_squares_term_is_the_same_cost_as_its_square(method):
    # the Gauss–Newton Hessian of a linear residual is exact: the same plan either way
    plans = [build_solver(_ocp(r), method).solve(X0, MASS, np.zeros(2))[0] for r in (0, 1)]
    np.testing.assert_allclose(plans[1].u, plans[0].u, atol=1e-7)
    np.testing.assert_allclose(plans[1].x, plans[0].x, atol=1e-7)


def test_a_nonlinear_least_squares_term_converges_to_ipopt():
    # a residual the exact Hessian of whose square is indefinite somewhere (atan)
    def ocp():
        return OCP(DOUBLE_INTEGRATOR, 15, 0.1,
                   stage_cost=lambda x, u, r: ca.sumsqr(x - r) + 0.1 * u * u,
                   stage_residual=lambda x, u, r: ca.atan(2 * x[1]) - 0.3,
                   terminal_cost=lambda x, r: 5 * ca.sumsqr(x - r))
    reference, _ = build_solver(ocp(), "ipopt").solve(X0, MASS, np.zeros(2))
    plan, status = build_solver(ocp(), "sqp", max_iter=100, tol=1e-10).solve(
        X0, MASS, np.zeros(2))
    assert status.success
    np.testing.assert_allclose(plan.u, reference.u, atol=1e-5)


def test_the_stage_residual_must_be_a_column():
    with pytest.raises(ValueError, match="stage_residual must accept"):
        OCP(DOUBLE_INTEGRATOR, 5, 0.1, stage_cost=lambda x, u, r: ca.sumsqr(x),
            terminal_cost=lambda x, r: ca.sumsqr(x),
            stage_residual=lambda x, u, r: x[7])  # out of range
    with pytest.raises(ValueError, match="must return a column"):
        OCP(DOUBLE_INTEGRATOR, 5, 0.1, stage_cost=lambda x, u, r: ca.sumsqr(x),
            terminal_cost=lambda x, r: ca.sumsqr(x),
            stage_residual=lambda x, u, r: ca.horzcat(x[0], x[1]))


def test_a_step_length_takes_that_fraction_of_the_gauss_newton_step():
    # on an LQ problem one full step from any guess is the solution; half a step is halfway
    ocp = _ocp(False)
    full, _ = build_solver(ocp, "rti").solve(X0, MASS, np.zeros(2))
    solver = build_solver(ocp, options=options_for("rti", step_length=0.5))
    cold = solver.cold_start(X0)
    half, status = solver.solve(X0, MASS, np.zeros(2), warm_start=cold)
    assert status.success
    np.testing.assert_allclose(half.u, 0.5 * (cold.u + full.u), atol=1e-8)
    np.testing.assert_allclose(half.x, 0.5 * (cold.x + full.x), atol=1e-8)


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5])
def test_a_step_length_outside_zero_one_is_refused(bad):
    with pytest.raises(ConfigError, match="step_length must be in"):
        options_for("rti", step_length=bad)
