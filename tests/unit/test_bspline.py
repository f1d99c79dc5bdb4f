"""B-spline utilities: exact reproduction of polynomials, sample-time invariance."""

import numpy as np
import pytest
from conftest import assert_close
from hypothesis import given, settings
from hypothesis import strategies as st

from hypermpc import bspline


@settings(max_examples=40, deadline=None)
@given(n=st.integers(5, 30), n_samples=st.integers(40, 400),
       coeffs=st.lists(st.floats(-3, 3), min_size=5, max_size=5))
def test_fit_reproduces_polynomials_of_the_spline_degree(n, n_samples, coeffs):
    tau = np.linspace(0, 1, n_samples)
    y = np.polyval(coeffs, tau)  # degree 4 = the spline's degree
    cp = bspline.fit_control_points(y, n)
    assert_close(bspline.evaluate(cp, tau), y, atol=1e-9, rtol=0)
    # ... and at times that were not sampled
    tau2 = np.random.default_rng(n).uniform(0, 1, 50)
    assert_close(bspline.evaluate(cp, tau2), np.polyval(coeffs, tau2), atol=1e-9, rtol=0)


def test_basis_partition_of_unity_and_clamped_ends():
    basis = bspline.basis_matrix(8, np.linspace(0, 1, 101))
    assert_close(basis.sum(axis=1), np.ones(101))
    assert_close(basis[0], np.eye(8)[0])
    assert_close(basis[-1], np.eye(8)[-1])
    assert (basis >= -1e-15).all()
    assert_close(bspline.clamped_knots(8), [0, 0, 0, 0, 0, .25, .5, .75, 1, 1, 1, 1, 1])


def test_sample_time_does_not_change_the_fit_of_a_smooth_signal():
    horizon = 2.5

    def signal(t):
        return np.sin(2.0 * t) + 0.3 * np.cos(5.0 * t)

    fits = []
    for dt in (0.01, 0.005, 0.033, 0.02):
        t = np.linspace(0, horizon, int(round(horizon / dt)) + 1)
        fits.append(bspline.fit_control_points(signal(t), 16))
    for cp in fits[1:]:
        assert_close(cp, fits[0], atol=2e-3, rtol=0)


def test_single_control_point_is_a_constant():
    cp = np.array([[1.5, -2.0]])
    assert_close(bspline.evaluate(cp, np.linspace(0, 1, 7)), np.tile(cp, (7, 1)))


def test_parameter_trajectory_extends_with_theta_const():
    cp = np.array([[2.0], [0.0], [0.5], [1.0], [1.0], [1.0]])
    theta_const = np.array([1.0])
    times = np.linspace(0, 5.0, 501)
    traj = bspline.parameter_trajectory(cp, times, horizon=2.5, theta_const=theta_const)
    inside = times <= 2.5
    assert_close(traj[inside], bspline.evaluate(cp, times[inside] / 2.5))
    assert_close(traj[~inside], 1.0)
    # the curve ends on the last control point, so the extension is continuous
    assert_close(traj[inside][-1], cp[-1])


def test_times_outside_the_unit_interval_are_rejected():
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        bspline.basis_matrix(6, np.array([0.0, 1.5]))
