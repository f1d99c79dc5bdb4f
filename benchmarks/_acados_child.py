"""The acados side of ``acados_compare.py``; runs in the acados virtual environment.

It needs only NumPy, CasADi and acados' Python template (not hypermpc): the problem arrives
as a JSON file with the continuous dynamics as a serialised CasADi function ``f(x, u, θ)``,
the cost matrices (or, for a general cost, its serialised stage, residual and terminal
functions: acados' external cost), bounds, interval lengths, the initial state and the θ
draws of every closed-loop step. It builds the OCP in acados' SQP-RTI (Gauss–Newton
Hessian, explicit RK4 with one step per interval, partial-condensing HPIPM), runs the same
closed loop as ours (the plan's first control simulated by one RK4 step of the nominal θ)
and writes the step times and states to a JSON file.

Usage: ``python _acados_child.py PROBLEM.json OUT.json`` (cwd: a scratch build folder).
"""

from __future__ import annotations

import ctypes
import json
import sys
import time

import casadi as ca
import numpy as np
from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver


def build(problem: dict, variant: dict) -> AcadosOcpSolver:
    f = ca.Function.deserialize(problem["dynamics"])
    nx, nu, n_p = f.size1_in(0), f.size1_in(1), f.size1_in(2)
    h = np.asarray(problem["intervals"], dtype=float)
    n = h.size
    moving = "x_refs" in problem  # a reference per step and node: carried in p = [θ, r]
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    general = "stage_cost" in problem  # an external cost: p = [θ, r, 1/h_k]
    p = ca.SX.sym("p", n_p + (nx if moving else 0) + (1 if general else 0))
    model = AcadosModel()
    model.name = f"{problem['name']}_{variant['name']}"
    model.x, model.u, model.p = x, u, p
    model.xdot = ca.SX.sym("xdot", nx)
    model.f_expl_expr = f(x, u, p[:n_p])
    model.f_impl_expr = model.xdot - model.f_expl_expr
    ocp = AcadosOcp()
    ocp.model = model
    ocp.dims.N = n  # the older acados API of the comma-deps-acados wheel
    nominal = np.asarray(problem["theta_nominal"], dtype=float)
    x_ref0 = np.asarray(problem["x_refs"][0][0] if moving else problem["x_ref"], dtype=float)
    if general:
        _external_cost(ocp, problem, x, u, p, n_p, h)
    else:
        _least_squares_cost(ocp, problem, x, u, p, n_p, h, moving, x_ref0)
    ocp.parameter_values = np.zeros(p.shape[0])
    ocp.parameter_values[:n_p] = nominal
    if moving:
        ocp.parameter_values[n_p:n_p + nx] = x_ref0
    if general:
        ocp.parameter_values[-1] = 1.0 / h[0]
    bounded = np.asarray(problem["bounded_states"], dtype=int)
    lower, upper = (np.asarray(problem[k], dtype=float) for k in ("x_lower", "x_upper"))
    ocp.constraints.x0 = np.asarray(problem["x0"], dtype=float)
    if bounded.size:
        ocp.constraints.idxbx = bounded
        ocp.constraints.lbx, ocp.constraints.ubx = lower, upper
        ocp.constraints.idxbx_e = bounded
        ocp.constraints.lbx_e, ocp.constraints.ubx_e = lower, upper
    bounded_u = np.asarray(problem.get("bounded_controls", []), dtype=int)
    if bounded_u.size:
        ocp.constraints.idxbu = bounded_u
        ocp.constraints.lbu = np.asarray(problem["u_lower"], dtype=float)
        ocp.constraints.ubu = np.asarray(problem["u_upper"], dtype=float)
    if problem["soft"]:  # ours: soft_l1·s + soft_l2·s² at nodes 1 … N − 1, hard at N
        l1, l2 = problem["soft_l1"], problem["soft_l2"]
        ocp.constraints.idxsbx = np.arange(bounded.size)
        k = bounded.size
        # acados scales a stage's slack penalty by its interval too (set per stage below)
        ocp.cost.zl = ocp.cost.zu = np.full(k, l1 / h[0])
        ocp.cost.Zl = ocp.cost.Zu = np.full(k, 2.0 * l2 / h[0])
    opts = ocp.solver_options
    opts.tf = float(h.sum())
    if not np.all(h == h[0]):
        opts.time_steps = h
    opts.nlp_solver_type = "SQP_RTI"
    opts.nlp_solver_step_length = float(problem.get("step_length", 1.0))
    opts.hessian_approx = "GAUSS_NEWTON"
    opts.integrator_type = "ERK"
    opts.sim_method_num_stages, opts.sim_method_num_steps = 4, 1
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.qp_solver_cond_N = variant["cond_n"] or n
    opts.hpipm_mode = variant["hpipm_mode"]
    opts.qp_solver_iter_max = 50
    opts.print_level = 0
    ocp.code_export_directory = f"c_generated_{model.name}"
    solver = AcadosOcpSolver(ocp, json_file=f"{model.name}.json", verbose=False)
    if problem["soft"]:
        k = bounded.size
        for stage in range(1, n):
            for field, value in (("zl", l1), ("zu", l1), ("Zl", 2.0 * l2), ("Zu", 2.0 * l2)):
                solver.cost_set(stage, field, np.full(k, value / h[stage]))
    return solver


def _least_squares_cost(ocp, problem, x, u, p, n_p, h, moving, x_ref0) -> None:
    """The pendulum's and the drone's quadratic cost as acados' least squares."""
    nx, nu = x.shape[0], u.shape[0]
    model = ocp.model
    # ½‖y − y_ref‖²_W per stage, which acados multiplies by the interval length:
    # W = 2·blkdiag(Q, R)/h_0 gives (h_k/h_0)·(eᵀQe + (u − u_ref)ᵀR(u − u_ref)), ours
    q, r, q_n = (np.asarray(problem[k], dtype=float) for k in ("Q", "R", "Q_terminal"))
    u_ref = np.asarray(problem.get("u_ref", np.zeros(nu)), dtype=float)
    ocp.cost.W = 2.0 * np.block([[q, np.zeros((nx, nu))], [np.zeros((nu, nx)), r]]) / h[0]
    ocp.cost.W_e = 2.0 * q_n
    if moving:  # y = [x − r; u], linear in (x, u): the same Gauss–Newton QP as LINEAR_LS
        ocp.cost.cost_type = ocp.cost.cost_type_e = "NONLINEAR_LS"
        model.cost_y_expr = ca.vertcat(x - p[n_p:], u)
        model.cost_y_expr_e = x - p[n_p:]
        ocp.cost.yref = np.concatenate([np.zeros(nx), u_ref])
        ocp.cost.yref_e = np.zeros(nx)
    else:
        ocp.cost.cost_type = ocp.cost.cost_type_e = "LINEAR_LS"
        ocp.cost.Vx = np.vstack([np.eye(nx), np.zeros((nu, nx))])
        ocp.cost.Vu = np.vstack([np.zeros((nx, nu)), np.eye(nu)])
        ocp.cost.Vx_e = np.eye(nx)
        ocp.cost.yref = np.concatenate([x_ref0, u_ref])
        ocp.cost.yref_e = x_ref0


def _external_cost(ocp, problem, x, u, p, n_p, h) -> None:
    """A general stage cost (the race's) as acados' external cost with our Hessian.

    Ours: ``ℓ(x, u, r) + ‖e(x, u, r)‖²`` per stage, unscaled, with the Hessian ``∇²ℓ +
    2 JᵀJ + ρ I`` (the residual's Gauss–Newton part, ``ρ`` the regularisation); acados
    multiplies stage ``k``'s cost by ``h_k``, so it gets them times ``p[-1] = 1/h_k``. The
    custom Hessian is in acados' order ``[u; x]``. The terminal cost: its exact Hessian
    plus ``ρ I``, unscaled."""
    nx, nu = x.shape[0], u.shape[0]
    model = ocp.model
    stage = ca.Function.deserialize(problem["stage_cost"])
    residual = ca.Function.deserialize(problem["residual"])
    terminal = ca.Function.deserialize(problem["terminal_cost"])
    rho = float(problem.get("hessian_regularisation", 0.0))
    r, inv_h = p[n_p:n_p + nx], p[-1]
    ux = ca.vertcat(u, x)
    cost = stage(x, u, r)
    e = residual(x, u, r)
    jac = ca.jacobian(e, ux)
    hess = ca.hessian(cost, ux)[0] + 2 * ca.mtimes(jac.T, jac) + rho * ca.SX.eye(nx + nu)
    model.cost_expr_ext_cost = inv_h * (cost + ca.sumsqr(e))
    model.cost_expr_ext_cost_custom_hess = inv_h * hess
    cost_n = terminal(x, r)
    model.cost_expr_ext_cost_e = cost_n
    model.cost_expr_ext_cost_custom_hess_e = ca.hessian(cost_n, x)[0] + rho * ca.SX.eye(nx)
    ocp.cost.cost_type = ocp.cost.cost_type_e = "EXTERNAL"


def closed_loop(solver: AcadosOcpSolver, problem: dict, name: str) -> dict:
    nx = len(problem["x0"])
    draws = np.asarray(problem["theta_draws"], dtype=float)  # [steps, N, P]
    nominal = np.asarray(problem["theta_nominal"], dtype=float)
    refs = np.asarray(problem["x_refs"], dtype=float) if "x_refs" in problem else None
    warmup = problem["warmup"]
    # the generated C function that sets one stage's parameters, called directly (the
    # template's ``set(k, "p", …)`` redoes its ctypes set-up on every call)
    update = getattr(solver.shared_lib, f"{name}_acados_update_params")
    update.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_double),
                       ctypes.c_int]
    update.restype = ctypes.c_int
    capsule = solver.capsule
    f = ca.Function.deserialize(problem["dynamics"])
    h0 = float(problem["intervals"][0])
    x = np.asarray(problem["x0"], dtype=float)
    if "guess_x" in problem:  # the first step's guess, as ours is given
        for k, row in enumerate(problem["guess_x"]):
            solver.set(k, "x", np.asarray(row, dtype=float))
        for k, row in enumerate(problem["guess_u"]):
            solver.set(k, "u", np.asarray(row, dtype=float))
    intervals = np.asarray(problem["intervals"], dtype=float)
    inv_h = 1.0 / np.append(intervals, intervals[-1])[:, None]  # the last row's unused
    steps, solves, internal, failures, states = [], [], [], 0, [x]
    for step, theta in enumerate(draws):
        if refs is not None:  # p_k = [θ_k, r_k] for k < N, p_N = [θ_N−1, r_N]
            theta = np.hstack([np.vstack([theta, theta[-1:]]), refs[step]])
        if "stage_cost" in problem:  # and 1/h_k: acados scales stage k's cost by h_k
            theta = np.hstack([theta, inv_h])
        theta = np.ascontiguousarray(theta)
        start = time.perf_counter()
        solver.set(0, "lbx", x)
        solver.set(0, "ubx", x)
        for k in range(theta.shape[0]):
            row = theta[k]
            update(capsule, k, row.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), row.size)
        t_solve = time.perf_counter()
        status = solver.solve()
        end = time.perf_counter()
        u0 = solver.get(0, "u")
        if step >= warmup:
            steps.append(end - start)
            solves.append(end - t_solve)
            internal.append(float(np.ravel(solver.get_stats("time_tot"))[0]))
            failures += int(status != 0)
        x = _rk4(f, x, u0, nominal, h0)
        states.append(x)
    ms = {k: np.asarray(v) * 1e3 for k, v in (("step", steps), ("solve", solves),
                                               ("internal", internal))}
    return {**{f"{k}_median": float(np.median(v)) for k, v in ms.items()},
            **{f"{k}_p95": float(np.percentile(v, 95)) for k, v in ms.items()},
            "failures": failures, "states": np.asarray(states).tolist(), "nx": nx}


def _rk4(f, x, u, theta, h):
    """The plant of the closed loop: one RK4 step of the nominal model (as ours)."""
    def ev(xx):
        return np.asarray(f(xx, u, theta)).ravel()
    k1 = ev(x)
    k2 = ev(x + 0.5 * h * k1)
    k3 = ev(x + 0.5 * h * k2)
    k4 = ev(x + h * k3)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def main(problem_file: str, out_file: str) -> None:
    problem = json.loads(open(problem_file).read())
    results = {}
    for variant in problem["variants"]:
        t0 = time.perf_counter()
        solver = build(problem, variant)
        build_s = time.perf_counter() - t0
        name = f"{problem['name']}_{variant['name']}"
        results[variant["name"]] = {**closed_loop(solver, problem, name), "build_s": build_s}
    with open(out_file, "w") as fh:
        json.dump(results, fh)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
