"""HPIPM called directly: the same steps as through CasADi, native soft bounds, condensing."""

import ctypes
import ctypes.util
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_close
from test_mpc import X_REF_UP, _pendulum_ocp, _speed_limited

from hypermpc.errors import ConfigError
from hypermpc.models import PENDULUM_MPC, QUADROTOR
from hypermpc.mpc import _hpipm, _hpipm_probe, build_solver, graded_intervals
from hypermpc.mpc._backends import auto_cond_n
from hypermpc.mpc._hpipm import library
from hypermpc.systems.drone.tracking import Tracking, TrackingConfig

pytestmark = pytest.mark.skipif(library()[0] is None,
                                reason=f"HPIPM's direct interface: {library()[1]}")


def _closed_loop(ocp, theta_draw, x0, x_ref, steps, **options):
    """States, first controls and statuses of a real-time closed loop on the OCP's model."""
    solver = build_solver(ocp, "rti", **options)
    rng = np.random.default_rng(0)
    x, plan, states, controls, statuses = np.asarray(x0, float), None, [], [], []
    for _ in range(steps):
        theta = theta_draw(rng)
        plan, status = solver.solve(x, theta, x_ref, plan.shifted() if plan else None)
        statuses.append(status)
        controls.append(plan.u[0].copy())
        x = np.asarray(ocp.discrete_dynamics(x, plan.u[0], theta[0] if theta.ndim > 1
                                             else theta)).ravel()
        states.append(x)
    return np.array(states), np.array(controls), statuses, solver


def _stagewise(ocp, spread=0.2):
    nominal = ocp.model.nominal
    return lambda rng: nominal * (1 + spread * rng.uniform(-1, 1, (ocp.n_nodes, nominal.size)))


@pytest.mark.parametrize("cond_n", [None, 6])
@pytest.mark.parametrize("soft", [False, True])
def test_direct_interface_takes_the_casadi_interfaces_steps(soft, cond_n):
    # The pendulum with the torque bound active, stage-wise θ: the direct interface (node 0
    # eliminated, the soft bound as HPIPM's soft constraint, optionally condensed) solves
    # the same QPs as CasADi's (slack controls and general rows, every stage).
    ocp = _pendulum_ocp(40, stage_parameters=True,
                        **(dict(soft_states=(2,), soft_l1=100.0, soft_l2=100.0,
                                soft_from_node=2) if soft else {}))
    loops = {}
    for interface in ("casadi", "direct"):
        loops[interface] = _closed_loop(ocp, _stagewise(ocp), [0.3, 0.0, 0.0], X_REF_UP, 40,
                                        qp_interface=interface, qp_cond_n=cond_n)
        assert all(s.success for s in loops[interface][2])
    assert loops["direct"][3]._backend.interface == "direct"
    assert loops["casadi"][3]._backend.interface == "casadi"
    # the torque bound is active at some step (else the soft bound would not be tested)
    assert np.max(np.abs(loops["casadi"][0][:, 2])) > 0.99
    assert_close(loops["direct"][0], loops["casadi"][0], atol=1e-7, rtol=0)
    assert_close(loops["direct"][1], loops["casadi"][1], atol=1e-6, rtol=0)


def test_direct_interface_soft_bounds_on_two_states_and_slacks_in_the_plan():
    # The speed-limited double integrator from v0 = 1.3: the hard bound cannot hold at the
    # first nodes; both states' boxes soft, the slacks in w are the violations.
    ocp = _speed_limited(10, soft_states=(0, 1), soft_l1=10.0, soft_l2=1.0)
    x0, ref = np.array([0.0, 1.3]), np.zeros(2)
    results = {}
    for interface in ("casadi", "direct"):
        solver = build_solver(ocp, "sqp", qp_interface=interface, qp_cond_n=None)
        plan, status = solver.solve(x0, ocp.model.nominal, ref)
        assert status.success, status
        results[interface] = plan
    assert_close(results["direct"].x, results["casadi"].x, atol=1e-7, rtol=0)
    assert_close(results["direct"].u, results["casadi"].u, atol=1e-7, rtol=0)
    assert results["direct"].x[1, 1] > 1.0  # the soft bound is violated where it must be


def test_direct_interface_on_a_graded_grid_and_with_several_controls():
    # The pendulum on a non-uniform grid, and the 13-state quadrotor with its four bounded
    # thrusts, condensed (the expansion reverses each block's stacked controls).
    ocp = _pendulum_ocp(30, stage_parameters=True)
    ocp = replace(ocp, dt=graded_intervals(0.01, 1.0, 30, 10))
    loops = [_closed_loop(ocp, _stagewise(ocp), [0.3, 0.0, 0.0], X_REF_UP, 25,
                          qp_interface=i, qp_cond_n=5) for i in ("casadi", "direct")]
    assert_close(loops[1][0], loops[0][0], atol=1e-7, rtol=0)

    task = Tracking.__new__(Tracking)
    task.settings, task.data = replace(TrackingConfig(), n_nodes=24), None
    drone = task.ocp(QUADROTOR)
    x_ref = np.zeros((25, 13))
    x_ref[:, 2], x_ref[:, 3], x_ref[:, 0] = 2.0, 1.0, np.linspace(0, 0.5, 25)
    x0 = np.array([0, 0, 1.8, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0.0])
    nominal = np.tile(QUADROTOR.nominal, (24, 1))
    loops = [_closed_loop(drone, lambda rng: nominal, x0, x_ref, 15, qp_interface=i,
                          qp_cond_n=c) for i, c in (("casadi", None), ("direct", 4))]
    assert all(s.success for s in loops[1][2])
    thrusts = loops[0][1]
    assert np.ptp(thrusts, axis=1).max() > 1.0  # the four thrusts differ: ordering matters
    # the thrusts saturate at 0 and 13 N: the interior points stop within ~1e-4 N of a bound
    assert_close(loops[1][1], thrusts, atol=1e-3, rtol=0)
    assert_close(loops[1][0], loops[0][0], atol=1e-5, rtol=0)


def test_direct_interface_budget_retry_and_acceptance():
    ocp = _pendulum_ocp()
    x0, theta = np.array([0.2, 0.5, 0.0]), PENDULUM_MPC.nominal
    two = {"hpipm": {"mode": "balance", "iter_max": 2}}
    _, status = build_solver(ocp, "rti", qp_options=two, qp_retry=False).solve(
        x0, theta, X_REF_UP)
    assert not status.success and "KKT residual" in status.message, status
    residual = status.kkt_residual
    plan, status = build_solver(ocp, "rti", qp_options=two, qp_retry=False,
                                qp_accept_tol=2 * residual).solve(x0, theta, X_REF_UP)
    assert status.success and status.inexact_qp == 1 and np.isfinite(plan.x).all(), status
    retried, status = build_solver(ocp, "rti", qp_options=two).solve(x0, theta, X_REF_UP)
    assert status.success and status.qp_retries == 1, status
    exact, _ = build_solver(ocp, "rti").solve(x0, theta, X_REF_UP)
    assert_close(retried.x, exact.x, atol=1e-6, rtol=0)
    # a budget stops the QP and applies its iterate, counted as a failure
    plan, status = build_solver(ocp, "rti", qp_budget=2).solve(x0, theta, X_REF_UP)
    assert status.status == "over_budget" and not status.success, status
    assert np.isfinite(plan.x).all()


def test_interface_choice_and_its_errors(monkeypatch):
    ocp = _pendulum_ocp()
    assert build_solver(ocp, "rti")._backend.interface == "direct"  # the default here
    # options only CasADi's interface knows: "auto" falls back, "direct" refuses
    special = {"hpipm": {"mode": "speed", "res_g_max": 1e-9}}
    assert build_solver(ocp, "rti", qp_options=special)._backend.interface == "casadi"
    with pytest.raises(ValueError, match="res_g_max"):
        build_solver(ocp, "rti", qp_options=special, qp_interface="direct")
    with pytest.raises(ValueError, match="qp_interface"):
        build_solver(ocp, "rti", qp_interface="native")
    with pytest.raises(ValueError, match="needs qp_solver='hpipm'"):
        build_solver(ocp, "rti", qp_solver="osqp", qp_interface="direct")
    for bad in (0, -3, 2.5, True, "all"):
        with pytest.raises(ValueError, match="qp_cond_n"):
            build_solver(ocp, "rti", qp_cond_n=bad)
    with pytest.raises(ValueError, match="compile=False"):
        build_solver(ocp, "rti", compile=False, qp_interface="direct")
    monkeypatch.setenv("HYPERMPC_COMPILE", "0")
    assert build_solver(ocp, "rti")._backend.interface == "casadi"
    with pytest.raises(ValueError, match="no C compiler"):
        build_solver(ocp, "rti", qp_interface="direct")


def test_default_condensing_horizon():
    assert auto_cond_n(10) is None and auto_cond_n(15) is None
    assert auto_cond_n(16) == 2 and auto_cond_n(80) == 10 and auto_cond_n(350) == 44


def test_soft_bound_trades_the_violation_against_the_cost_as_the_penalty_says():
    # A reference speed of 2 beyond the soft bound |v| <= 1: the optimum violates the bound
    # by an amount set by soft_l1·s + soft_l2·s² against the tracking cost, so both weights
    # of HPIPM's soft constraint matter (IPOPT on the same transcription is the reference).
    ocp = _speed_limited(10, soft_states=(1,), soft_l1=0.1, soft_l2=2.0)
    x0 = np.array([0.0, 1.0])
    ref = np.column_stack([0.2 * np.arange(11), np.full(11, 2.0)])  # p = 2·t, v = 2
    ipopt, status = build_solver(ocp, "ipopt").solve(x0, ocp.model.nominal, ref)
    assert status.success
    direct, status = build_solver(ocp, "sqp", qp_interface="direct").solve(
        x0, ocp.model.nominal, ref)
    assert status.success
    assert_close(direct.x, ipopt.x, atol=1e-6, rtol=0)
    assert_close(direct.u, ipopt.u, atol=1e-6, rtol=0)
    # violated by a traded-off amount: less than the dynamics allow (+0.05 per interval)
    assert 0.1 < direct.x[:, 1].max() - 1.0 < 0.2


@pytest.fixture
def fresh_library():
    """The interface loaded (and probed) again, before and after the test."""
    _hpipm._library.cache_clear()
    yield
    _hpipm._library.cache_clear()


def test_a_mismatched_declaration_falls_back_to_casadi_with_a_warning(monkeypatch,
                                                                       fresh_library):
    class Wider(ctypes.Structure):  # a declaration that disagrees with the C side's struct
        _fields_ = [*_hpipm.HmProblem._fields_, ("extra", ctypes.c_double)]

    monkeypatch.setattr(_hpipm, "HmProblem", Wider)
    ocp = _pendulum_ocp()
    with pytest.warns(_hpipm.HpipmInterfaceWarning, match="does not match"):
        solver = build_solver(ocp, "rti")
    assert solver.qp_interface == "casadi"
    plan, status = solver.solve(np.array([0.2, 0.5, 0.0]), PENDULUM_MPC.nominal, X_REF_UP)
    assert status.success and np.isfinite(plan.x).all(), status
    with pytest.raises(ConfigError, match="the C structs are"):
        build_solver(ocp, "rti", qp_interface="direct")


def test_the_probe_solves_a_known_qp_and_rejects_a_wrong_answer(monkeypatch, tmp_path):
    lib, _ = library()
    copy = tmp_path / "interface.so"  # no marker beside it: the self-test runs
    shutil.copy(lib._name, copy)
    assert _hpipm.probe(copy) == "" and Path(f"{copy}.probed").exists()
    # the self-test compares HPIPM's step with NumPy's KKT solution: a wrong one is caught
    assert _hpipm_probe.main([str(copy)]) == 0
    wrong = _hpipm_probe.expected_step() + 1e-6
    monkeypatch.setattr(_hpipm_probe, "expected_step", lambda: wrong)
    assert _hpipm_probe.main([str(copy)]) == 1
    # a library without the interface's entry points, or of another layout version
    assert "entry points" in _hpipm.probe(Path(ctypes.util.find_library("m") or "libm.so.6"))
    monkeypatch.setattr(_hpipm, "ABI", _hpipm.ABI + 1)
    assert "layout version" in _hpipm.probe(copy)


@pytest.mark.parametrize("cond_n", [None, 6])
def test_a_qp_that_ends_in_nan_does_not_poison_the_next_ones(cond_n):
    # In the race, once a QP had ended in NaN every later QP on the same HPIPM memory failed
    # with NaN too; the interface now gives the next QP fresh memory.
    ocp = _pendulum_ocp(40, stage_parameters=True, soft_states=(2,), soft_l1=100.0,
                        soft_l2=100.0, soft_from_node=2)
    solver = build_solver(ocp, "rti", qp_interface="direct", qp_cond_n=cond_n)
    theta = np.tile(ocp.model.nominal, (ocp.n_nodes, 1))
    x0 = np.array([0.3, 0.0, 0.0])
    clean, status = solver.solve(x0, theta, X_REF_UP)
    assert status.success
    qp = solver._backend.qp.qp  # the direct interface's C side
    w = solver._pack(solver.cold_start(x0))
    qp.linearise(np.concatenate([w, x0, theta.ravel(), np.tile(X_REF_UP, ocp.n_nodes + 1)]))
    qp.stage.grad[:, 3] = np.nan  # a QP whose data hold NaN
    assert qp.step(w, x0, 0).status == 3 and qp.renewals == 1  # HPIPM's NaN status
    solver.reset()
    again, status = solver.solve(x0, theta, X_REF_UP)
    assert status.success
    np.testing.assert_array_equal(again.u, clean.u)
