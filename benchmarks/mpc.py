"""Pendulum MPC step time: real-time iteration with stage-wise vs constant θ, and IPOPT.

The paper's pendulum MPC (appendix B.4; R = 1e-8 as in the authors' code): x = [q, dq, τ],
u = dτ/dt, ℓ = (x − x_ref)ᵀQ(x − x_ref) + uᵀRu with Q = diag(1, 0.1, 0.001), R = 1e-8,
ℓ_N = 10·(x − x_ref)ᵀQ(x − x_ref), |τ| ≤ 1, x_ref = [π, 0, 0], dt = 0.01 s. Closed loop on
the nominal model itself: the plan's first control is simulated with the OCP's RK4 step to
give the next x0, and the shifted plan is the next warm start. The step time is the wall
time of one ``MPCSolver.solve`` call (input checks, linearisation, QP, unpacking), median
and 95th percentile over ``repeats`` steps after a short warm-up.

Configurations at N = 80 and at the swing-up experiment's N = 350, all with the experiment's
soft torque bound: (a) a constant-parameter OCP (one θ for the horizon), (b) stage-wise θ, a
new random ±20 % trajectory every step (what HyperPM feeds), (c) IPOPT on (b) at N = 80,
(b') (b) with the paper's hard torque bound at N = 80; (d) HyperPM + MPC, the whole
Algorithm-1 step on the swing-up OCP (inference, solve, total).
``--candidates`` also times the solver candidates that were compared for ``method="rti"``
(FATROP then prints its banner once; the JSON is still the last line); ``--condensing`` the
direct HPIPM interface's partial-condensing horizons and CasADi's interface at N = 80 and
350 (``mpc_step_ms_n{N}_cond{K}``, ``_none``, ``_casadi``).

Usage: ``python benchmarks/mpc.py [--repeats 200] [--candidates] [--condensing]``; prints
one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time

import casadi as ca
import numpy as np

from hypermpc.models import PENDULUM_MPC
from hypermpc.mpc import OCP, Plan, build_solver

Q = np.diag([1.0, 0.1, 0.001])
R = 1e-8
X_REF = np.array([np.pi, 0.0, 0.0])
X0 = np.array([0.5, 0.0, 0.0])
WARMUP = 5
N_EXPERIMENT = 350
"""The swing-up experiment's horizon (``hypermpc.systems.pendulum.swingup``)."""


def hyperpm_loop(n_nodes: int, repeats: int, seed: int = 0) -> dict:
    """HyperPM + real-time MPC per control step (Algorithm 1) on the swing-up OCP.

    The quick preset's HyperPM architecture with untrained weights (the cost of a forward
    pass does not depend on the weights) feeds the stage-wise θ; the plant is the OCP's own
    RK4 step with nominal θ. Returns median/p95 of inference, solve and the whole step (ms).
    """
    import jax

    from hypermpc.models import PENDULUM
    from hypermpc.mpc.controller import HyperMPC, PredictorParameters
    from hypermpc.predictors import HistoryNormaliser, build_predictor
    from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig
    from hypermpc.systems.pendulum.system import QUICK

    rng = np.random.default_rng(seed)
    spec = QUICK.spec("hyperpm")
    normaliser = HistoryNormaliser.fit(PENDULUM, rng.normal(size=(64, QUICK.history, 2)),
                                       rng.normal(size=(64, QUICK.history, 1)))
    predictor = build_predictor(spec, PENDULUM, normaliser, horizon=QUICK.horizon,
                                key=jax.random.PRNGKey(seed))
    config = SwingUpConfig(n_nodes=n_nodes)
    ocp = SwingUp(config).ocp()
    source = PredictorParameters(predictor, n_nodes=n_nodes, dt=config.dt, sample_time=0.01,
                                 horizon=QUICK.horizon)
    mpc = HyperMPC(build_solver(ocp, "rti"), source, history_length=QUICK.history,
                   planned_length=QUICK.horizon, sample_time=0.01, nu=1,
                   plan_controls=lambda plan: plan.x[1:, 2:3])
    x = np.array([0.3, 0.0, 0.0])
    mpc.reset(x[:2])
    inference, solve, total = [], [], []
    for step in range(WARMUP + repeats):
        start = time.perf_counter()
        plan, info = mpc.step(x, X_REF)
        mpc.observe(x[:2], plan.x[1, 2:3])
        elapsed = time.perf_counter() - start
        if step >= WARMUP:
            inference.append(info.inference_s)
            solve.append(info.solve_s)
            total.append(elapsed)
        x = np.asarray(ocp.discrete_dynamics(x, plan.u[0], PENDULUM.nominal)).ravel()
    out = {}
    for key, values in (("inference", inference), ("solve", solve), ("total", total)):
        ms = np.asarray(values) * 1e3
        out[f"hyperpm_mpc_{key}_ms_n{n_nodes}"] = float(np.median(ms))
        out[f"hyperpm_mpc_{key}_ms_n{n_nodes}_p95"] = float(np.percentile(ms, 95))
    return out


def pendulum_ocp(n_nodes: int, stage_parameters: bool = True, soft: bool = True) -> OCP:
    """The paper's pendulum OCP with ``n_nodes`` intervals of 0.01 s.

    ``soft``: the swing-up experiment's soft torque bound from node 2 on (its default
    weights, :class:`~hypermpc.systems.pendulum.swingup.SwingUpConfig`); False: the paper's
    hard bound at every node.
    """
    from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig

    swingup = SwingUp(SwingUpConfig()).ocp()
    keys = ("soft_states", "soft_l1", "soft_l2", "soft_from_node")
    options = {k: getattr(swingup, k) for k in keys} if soft else {}
    return OCP(PENDULUM_MPC, n_nodes, 0.01,
               stage_cost=lambda x, u, r: ca.bilin(Q, x - r, x - r) + R * ca.sumsqr(u),
               terminal_cost=lambda x, r: 10.0 * ca.bilin(Q, x - r, x - r),
               x_lower=[-np.inf, -np.inf, -1.0], x_upper=[np.inf, np.inf, 1.0],
               stage_parameters=stage_parameters, **options)


class _NlpCandidate:
    """A CasADi ``nlpsol`` on the OCP's transcription behind the ``solve`` interface."""

    def __init__(self, ocp: OCP, nlpsol: ca.Function):
        self.ocp, self.nlpsol = ocp, nlpsol

    def solve(self, x0, theta, x_ref, warm_start=None):
        ocp, tr = self.ocp, self.ocp.transcription
        n, nx = ocp.n_nodes, ocp.nx
        plan = warm_start or Plan(np.tile(x0, (n + 1, 1)), np.zeros((n, ocp.nu)))
        w = np.concatenate([np.hstack([plan.x[:-1], plan.u]).ravel(), plan.x[-1]])
        lower, upper = tr.w_lower.copy(), tr.w_upper.copy()
        lower[:nx] = upper[:nx] = x0
        p = np.concatenate([np.ravel(theta), np.ravel(np.broadcast_to(x_ref, (n + 1, nx)))])
        w = np.asarray(self.nlpsol(x0=w, p=p, lbx=lower, ubx=upper, lbg=0, ubg=0)["x"]).ravel()
        body = w[:-nx].reshape(n, nx + ocp.nu)
        # sqpmethod/FATROP report their iteration limit; it is the budget here, not a failure.
        return Plan(np.vstack([body[:, :nx], w[-nx:]]), body[:, nx:]), None


def closed_loops(solvers: dict, repeats: int, seed: int = 0) -> dict:
    """Step times (ms) and failures of several solvers in the nominal closed loop.

    The loops run in lockstep, one step of each solver in turn, so that the load drifts of a
    shared machine affect every configuration alike (run one after the other, the ratios
    drifted by 10-20 %).

    Args:
        solvers: ``name -> (solver, stagewise)``; ``stagewise`` draws a new ±20 % θ
            trajectory ``[N, P]`` every step, otherwise θ is the nominal ``[P]``.
        repeats: timed steps after ``WARMUP`` untimed ones.
        seed: seed of the θ draws (the same draws for every stage-wise solver).

    Returns:
        ``name -> {"median", "p95", "failures", "states"}`` (``states``: the closed-loop
        trajectory ``[WARMUP + repeats + 1, nx]``).
    """
    rng = np.random.default_rng(seed)
    nominal = PENDULUM_MPC.nominal
    state = {name: {"x": X0.copy(), "warm": None, "times": [], "failures": 0, "xs": [X0]}
             for name in solvers}
    for step in range(WARMUP + repeats):
        draws = {}
        for name, (solver, stagewise) in solvers.items():
            ocp, st = solver.ocp, state[name]
            if stagewise and ocp.n_nodes not in draws:
                draws[ocp.n_nodes] = nominal * rng.uniform(0.8, 1.2, (ocp.n_nodes, nominal.size))
            theta = draws[ocp.n_nodes] if stagewise else nominal
            start = time.perf_counter()
            plan, status = solver.solve(st["x"], theta, X_REF, warm_start=st["warm"])
            elapsed = time.perf_counter() - start
            if step >= WARMUP:
                st["times"].append(elapsed)
                st["failures"] += status is not None and not status.success
            st["x"] = np.asarray(ocp.discrete_dynamics(st["x"], plan.u[0], nominal)).ravel()
            st["xs"].append(st["x"])
            st["warm"] = plan.shifted()
    out = {}
    for name, st in state.items():
        ms = np.asarray(st["times"]) * 1e3
        out[name] = {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                     "failures": st["failures"], "states": np.asarray(st["xs"])}
    return out


def candidates(repeats: int, n_nodes: int = 80) -> dict:
    """Median step time (ms) of the real-time candidates on the constant-θ closed loop.

    On the hard-bound OCP: the NLP candidates take the plain gaps as their constraints.
    """
    ocp = pendulum_ocp(n_nodes, stage_parameters=False, soft=False)
    solvers = {f"gn_rti_{qp}": (build_solver(ocp, "rti", qp_solver=qp), False)
               for qp in ("hpipm", "piqp", "osqp", "qrqp")}
    tr, nx, n = ocp.transcription, ocp.nx, ocp.n_nodes
    # FATROP wants the gaps as x_{k+1} − F(x_k, u_k); the sign changes nothing else.
    nlp = {"x": tr.w, "p": ca.vertcat(tr.theta, tr.x_ref), "f": tr.objective, "g": -tr.gaps}
    hpipm = {"N": n, "nx": [nx] * (n + 1), "nu": [ocp.nu] * n + [0], "ng": [0] * (n + 1),
             "inf": 1e6, "hpipm": {"mode": "speed_abs", "res_m_max": 1e-10},
             "error_on_fail": False}
    quiet = {"print_time": False, "error_on_fail": False}
    solvers["sqpmethod_hpipm_1it"] = (_NlpCandidate(ocp, ca.nlpsol("c1", "sqpmethod", nlp, {
        **quiet, "qpsol": "hpipm", "qpsol_options": hpipm, "max_iter": 1, "max_iter_ls": 0,
        "convexify_strategy": "regularize", "print_header": False, "print_iteration": False,
        "print_status": False})), False)
    for iters in (1, 3):
        solvers[f"fatrop_{iters}it"] = (_NlpCandidate(ocp, ca.nlpsol(
            f"c_fatrop{iters}", "fatrop", nlp, {
                **quiet, "structure_detection": "auto", "equality": [True] * (n * nx),
                "expand": True, "fatrop": {"max_iter": iters, "print_level": 0}})), False)
    solvers["ipopt"] = (build_solver(ocp, "ipopt"), False)
    stats = closed_loops(solvers, repeats)
    out = {}
    for name, st in stats.items():
        out[f"candidate_{name}_ms"] = st["median"]
        # Closed-loop agreement with the converged IPOPT loop: the correctness check.
        out[f"candidate_{name}_max_state_dev_from_ipopt"] = float(
            np.abs(st["states"] - stats["ipopt"]["states"]).max())
    return out


CONDENSING = (None, 5, 10, 20, 40, 80)
"""Partial-condensing horizons timed by ``--condensing`` (None: HPIPM on every stage)."""


def condensing(repeats: int) -> dict:
    """Median step (ms) of the stage-wise soft-bound OCP at N = 80 and 350 per
    partial-condensing horizon of the direct HPIPM interface, and through CasADi's
    interface, interleaved in one closed loop per N (``docs/decisions.md``)."""
    out = {}
    for n in (80, N_EXPERIMENT):
        ocp = pendulum_ocp(n)
        solvers = {f"cond{c}" if c else "none": (build_solver(ocp, "rti", qp_cond_n=c), True)
                   for c in CONDENSING if c is None or c < n}
        solvers["casadi"] = (build_solver(ocp, "rti", qp_interface="casadi"), True)
        for name, st in closed_loops(solvers, repeats).items():
            out[f"mpc_step_ms_n{n}_{name}"] = st["median"]
    return out


def run(repeats: int = 200, with_candidates: bool = False,
        with_condensing: bool = False) -> dict:
    """All figures of this benchmark as a flat dict (times in milliseconds)."""
    results = {"mpc_repeats": repeats}
    start = time.perf_counter()
    stagewise_80 = build_solver(pendulum_ocp(80), "rti")
    results["mpc_build_s_n80"] = time.perf_counter() - start
    n80 = closed_loops({
        "stagewise": (stagewise_80, True),
        "const": (build_solver(pendulum_ocp(80, stage_parameters=False), "rti"), False),
        "same_theta": (build_solver(pendulum_ocp(80), "rti"), False),
        "hard_bound": (build_solver(pendulum_ocp(80, soft=False), "rti"), True),
        "ipopt": (build_solver(pendulum_ocp(80), "ipopt"), True)}, repeats)
    n_exp = closed_loops({
        "stagewise": (build_solver(pendulum_ocp(N_EXPERIMENT), "rti"), True),
        "const": (build_solver(pendulum_ocp(N_EXPERIMENT, stage_parameters=False), "rti"),
                  False)}, repeats)
    for n, stats in ((80, n80), (N_EXPERIMENT, n_exp)):
        results.update({f"mpc_step_ms_n{n}": stats["stagewise"]["median"],
                        f"mpc_step_ms_n{n}_p95": stats["stagewise"]["p95"],
                        f"mpc_step_ms_n{n}_const": stats["const"]["median"],
                        f"mpc_step_ms_n{n}_const_p95": stats["const"]["p95"],
                        f"mpc_failures_n{n}": stats["stagewise"]["failures"]
                        + stats["const"]["failures"]})
    results["mpc_step_ms_n80_same_theta_stagewise_ocp"] = n80["same_theta"]["median"]
    results["mpc_step_ms_n80_hard_bound"] = n80["hard_bound"]["median"]
    results["soft_over_hard_bound_ratio"] = (results["mpc_step_ms_n80"]
                                             / results["mpc_step_ms_n80_hard_bound"])
    results["ipopt_step_ms_n80"] = n80["ipopt"]["median"]
    results["ipopt_step_ms_n80_p95"] = n80["ipopt"]["p95"]
    results["ipopt_failures_n80"] = n80["ipopt"]["failures"]
    results["stagewise_over_const_ratio"] = (results["mpc_step_ms_n80"]
                                             / results["mpc_step_ms_n80_const"])
    results["ipopt_over_realtime_ratio"] = (results["ipopt_step_ms_n80"]
                                            / results["mpc_step_ms_n80"])
    results[f"stagewise_over_const_ratio_n{N_EXPERIMENT}"] = (
        results[f"mpc_step_ms_n{N_EXPERIMENT}"] / results[f"mpc_step_ms_n{N_EXPERIMENT}_const"])
    for n in (80, N_EXPERIMENT):
        results.update(hyperpm_loop(n, repeats))
    if with_candidates:
        results.update(candidates(repeats))
    if with_condensing:
        results.update(condensing(repeats))
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200, help="timed closed-loop steps")
    parser.add_argument("--candidates", action="store_true",
                        help="also time the real-time solver candidates")
    parser.add_argument("--condensing", action="store_true",
                        help="also time the partial-condensing horizons")
    args = parser.parse_args()
    print(json.dumps(run(args.repeats, args.candidates, args.condensing)))
