"""Drone MPC step time at the tracking task's N = 160 (13 states, 4 thrusts, stage-wise θ).

The tracking task's own OCP (``hypermpc.systems.drone.tracking``: the paper's weights,
thrusts 0–13 N, dt = 0.01 s) in a closed loop on the nominal model: the plan's first
thrusts are simulated with the OCP's RK4 step, the reference is a slow circle at 2 m, and
the shifted plan warm-starts the next step. Four configurations: the solve alone with a
constant θ trajectory (``drone_mpc_step_ms_n160``, p95 ``drone_mpc_step_p95_ms_n160``), the
same with the QP through CasADi's HPIPM interface instead of the direct one
(``drone_mpc_step_ms_n160_casadi``), the whole HyperMPC step with the quick preset's
untrained HyperPM feeding the forces (``drone_hyperpm_mpc_*``: inference, solve, total),
and the residual model's OCP
(``drone_res_mpc_step_ms_n160``: the network's 458 weights are parameters of every stage).

Usage: ``python benchmarks/drone_mpc.py [--repeats 200]``; prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

from hypermpc.models import QUADROTOR
from hypermpc.mpc import build_solver
from hypermpc.mpc.controller import HyperMPC, PredictorParameters
from hypermpc.predictors import HistoryNormaliser, build_predictor
from hypermpc.systems.drone.system import QUICK
from hypermpc.systems.drone.tracking import Tracking, TrackingConfig

WARMUP = 10
N_NODES = TrackingConfig().n_nodes


def _reference(ocp, step: int) -> np.ndarray:
    t = (step + np.arange(ocp.n_nodes + 1)) * ocp.dt
    x_ref = np.zeros((ocp.n_nodes + 1, 13))
    x_ref[:, 0], x_ref[:, 1], x_ref[:, 2] = np.sin(0.5 * t), 1 - np.cos(0.5 * t), 2.0
    x_ref[:, 3] = 1.0
    return x_ref


class _Task(Tracking):
    """The tracking task's OCP without data (the benchmark gives its own reference)."""

    def __init__(self, settings):
        self.settings, self.data = settings, None


def _stats(values) -> tuple[float, float]:
    ms = np.asarray(values) * 1e3
    return float(np.median(ms)), float(np.percentile(ms, 95))


def _loop(ocp, step, repeats: int, plant_theta=QUADROTOR.nominal) -> dict:
    """``step(x, k) -> (plan, inference s, solve s, ok)``; the OCP's model is the plant."""
    x = np.array([0, 0, 2.0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    inference, solve, total, failures = [], [], [], 0
    for k in range(WARMUP + repeats):
        start = time.perf_counter()
        plan, t_inf, t_solve, ok = step(x, k)
        elapsed = time.perf_counter() - start
        if k >= WARMUP:
            inference.append(t_inf)
            solve.append(t_solve)
            total.append(elapsed)
            failures += not ok
        x = np.asarray(ocp.discrete_dynamics(x, plan.u[0], plant_theta)).ravel()
    return {"inference": _stats(inference), "solve": _stats(solve), "total": _stats(total),
            "failures": failures}


def run(repeats: int = 200) -> dict:
    task = _Task(TrackingConfig())
    results = {}
    ocp = task.ocp(QUADROTOR)
    start = time.perf_counter()
    solver = build_solver(ocp, "rti")
    results["drone_mpc_build_s_n160"] = time.perf_counter() - start
    theta = np.tile(QUADROTOR.nominal, (ocp.n_nodes, 1))

    def constant(x, k):
        plan, status = solver.solve(x, theta, _reference(ocp, k))
        return plan, 0.0, status.solve_time_s, status.success

    loop = _loop(ocp, constant, repeats)
    results["drone_mpc_step_ms_n160"], results["drone_mpc_step_p95_ms_n160"] = loop["solve"]
    results["drone_mpc_failures_n160"] = loop["failures"]

    # the same loop with the QP through CasADi's interface: our step before the direct one
    through_casadi = build_solver(ocp, "rti", qp_interface="casadi")

    def casadi_step(x, k):
        plan, status = through_casadi.solve(x, theta, _reference(ocp, k))
        return plan, 0.0, status.solve_time_s, status.success

    loop = _loop(ocp, casadi_step, max(20, repeats // 2))
    results["drone_mpc_step_ms_n160_casadi"], results["drone_mpc_step_p95_ms_n160_casadi"] = \
        loop["solve"]

    rng = np.random.default_rng(0)
    normaliser = HistoryNormaliser.fit(QUADROTOR, rng.normal(size=(64, QUICK.history, 13)),
                                       rng.uniform(0, 13, size=(64, QUICK.history, 4)))
    predictor = build_predictor(QUICK.spec("hyperpm"), QUADROTOR, normaliser,
                                horizon=QUICK.horizon, key=jax.random.PRNGKey(0))
    source = PredictorParameters(predictor, n_nodes=ocp.n_nodes, dt=ocp.dt, sample_time=0.01,
                                 horizon=QUICK.horizon)
    mpc = HyperMPC(build_solver(ocp, "rti"), source, history_length=QUICK.history,
                   planned_length=QUICK.horizon, sample_time=0.01, nu=4)
    mpc.reset(np.array([0, 0, 2.0, 1] + [0.0] * 9), task.initial_control())

    def hyper(x, k):
        plan, info = mpc.step(x, _reference(ocp, k))
        mpc.observe(x, plan.u[0])
        return plan, info.inference_s, info.solve_s, info.status.success

    loop = _loop(ocp, hyper, repeats)
    for key in ("inference", "solve", "total"):
        results[f"drone_hyperpm_mpc_{key}_ms_n160"], \
            results[f"drone_hyperpm_mpc_{key}_ms_n160_p95"] = loop[key]

    res_spec = QUICK.spec("res")
    res = build_predictor(res_spec, QUADROTOR, normaliser, horizon=QUICK.horizon,
                          key=jax.random.PRNGKey(1))
    res_ocp = task.ocp(res.model)
    res_solver = build_solver(res_ocp, "rti")
    res_theta = np.tile(np.asarray(res.theta_const, dtype=float), (res_ocp.n_nodes, 1))

    def residual(x, k):
        plan, status = res_solver.solve(x, res_theta, _reference(res_ocp, k))
        return plan, 0.0, status.solve_time_s, status.success

    loop = _loop(res_ocp, residual, max(20, repeats // 4), res_theta[0])
    results["drone_res_mpc_step_ms_n160"], results["drone_res_mpc_step_p95_ms_n160"] = \
        loop["solve"]
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    results = run(parser.parse_args().repeats)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
