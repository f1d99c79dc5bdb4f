"""The Gauss–Newton QP of an OCP in one function of ``z = [w, x0, θ, x_ref]``.

For the step ``Δw`` of ``w = [x_0, v_0, x_1, v_1, …, x_N]`` (``v_k = [u_k, s_k]``) the QP
needs the cost's Hessian (block diagonal: one ``[x_k, v_k]`` block per stage and the terminal
one) and gradient, the shooting gaps ``F(x_k, u_k, θ_k) − x_{k+1}`` with their Jacobian
``[∂F/∂(x_k, v_k), −I]``, the soft-bound rows and the bounds. Two ways to evaluate it, with
the same values to the last bit:

- with a C compiler: one SX function of a stage ``(x_k, v_k, θ_k, r_k, x_{k+1})`` compiled to
  native code (:mod:`hypermpc.mpc._compile`) and mapped over the horizon, the QP matrices
  assembled from its blocks by an MX function (their sparsity is fixed, so the QP solver is
  built once) — much faster for a model such as the 13-state quadrotor;
- without: one SX function of the whole horizon in CasADi's virtual machine, the faster of
  the two there.
"""

from __future__ import annotations

import casadi as ca

from hypermpc.mpc._compile import compiled, compiler
from hypermpc.mpc.ocp import OCP

__all__ = ["Linearisation", "build_linearisation", "build_stage_blocks"]


class Linearisation:
    """``linearise(z) -> (H, g, A, lba, uba, lbx, ubx, checksum)`` for ``z = [w, x0, θ, r]``.

    Attributes:
        function: the CasADi function.
        compiled: whether the stage functions run as native code.
    """

    def __init__(self, function: ca.Function, is_compiled: bool):
        self.function, self.compiled = function, is_compiled

    def __call__(self, z):
        return self.function(z)


def _stage_functions(ocp: OCP, regularisation: float) -> tuple[ca.Function, ca.Function]:
    nx, nu, ns, p = ocp.nx, ocp.nu, ocp.n_soft, ocp.n_params
    nv = nu + ns
    xv, th = ca.SX.sym("xv", nx + nv), ca.SX.sym("theta", p)
    r, x_next, soft_on = ca.SX.sym("r", nx), ca.SX.sym("x_next", nx), ca.SX.sym("soft_on")
    x, u, s = xv[:nx], xv[nx:nx + nu], xv[nx + nu:]
    # a uniform grid bakes its interval in; a non-uniform one takes it as an input per stage
    h = ca.SX.sym("h") if not ocp.uniform else float(ocp.intervals[0])
    cost = ocp.stage_cost(x, u, r)
    if ocp.cost_per_second:
        cost = h * cost
    if ns:
        cost = cost + soft_on * (ocp.soft_l1 * ca.sum1(s) + ocp.soft_l2 * ca.sumsqr(s))
    hessian, gradient = ca.hessian(cost, xv)
    e, _ = ocp.residual_terms(x, u, r)
    if e.shape[0]:  # least squares: the Gauss–Newton Hessian 2 JᵀJ
        jac_e = ca.jacobian(e, xv)
        scale = 2 * h if ocp.cost_per_second else 2
        hessian = hessian + scale * ca.mtimes(jac_e.T, jac_e)
        gradient = gradient + scale * ca.mtimes(jac_e.T, e)
    if regularisation > 0:
        hessian = hessian + regularisation * ca.SX.eye(nx + nv)
    if ocp.uniform:
        x_plus, inputs = ocp.discrete_dynamics(x, u, th), [xv, th, r, x_next, soft_on]
    else:
        x_plus, inputs = ocp.interval_dynamics(x, u, th, h), [xv, th, r, x_next, soft_on, h]
    soft = list(ocp.soft_states)
    con = ca.vertcat(x[soft] + s, x[soft] - s) if ns else ca.SX(0, 1)
    stage = ca.Function("hypermpc_stage", inputs,
                        [x_plus - x_next, ca.jacobian(x_plus, xv), gradient,
                         ca.densify(hessian), con])
    xn, rn = ca.SX.sym("x", nx), ca.SX.sym("r", nx)
    h_n, g_n = ca.hessian(ocp.terminal_cost(xn, rn), xn)
    if regularisation > 0:
        h_n = h_n + regularisation * ca.SX.eye(nx)
    terminal = ca.Function("hypermpc_terminal", [xn, rn], [g_n, ca.densify(h_n)])
    return stage, terminal


def _over_the_horizon(ocp: OCP, stage: ca.Function, terminal: ca.Function):
    """``(z, stage outputs, terminal outputs)``: the stage function mapped over the horizon
    and the terminal one, as MX of one stacked input ``z = [w, x0, θ, x_ref]``."""
    tr = ocp.transcription
    n, nx, ns, rows = ocp.n_nodes, ocp.nx, ocp.n_soft, ocp.n_theta_rows
    n_w = tr.w.shape[0]
    z = ca.MX.sym("z", n_w + nx + ocp.n_params * rows + nx * (n + 1))
    w = z[:n_w]
    offset = n_w + nx
    theta = ca.reshape(z[offset:offset + ocp.n_params * rows], ocp.n_params, rows)
    x_ref = ca.reshape(z[offset + ocp.n_params * rows:], nx, n + 1)
    body = ca.reshape(w[:n_w - nx], nx + ocp.nu + ns, n)
    x_n = w[n_w - nx:]
    x_next = ca.horzcat(body[:nx, 1:], x_n) if n > 1 else x_n
    soft_on = ca.DM([[1.0 if ns and k >= ocp.soft_from_node else 0.0 for k in range(n)]])
    args = [body, theta if rows == n else ca.repmat(theta, 1, n), x_ref[:, :n], x_next,
            soft_on] + ([] if ocp.uniform else [ca.DM(ocp.intervals[None])])
    return z, stage.map(n)(*args), terminal(x_n, x_ref[:, n])


def build_linearisation(ocp: OCP, regularisation: float = 0.0, compile: bool = True
                        ) -> tuple[Linearisation, ca.Sparsity, ca.Sparsity]:
    """The linearisation of ``ocp`` and the sparsity of its Hessian and constraint Jacobian."""
    tr = ocp.transcription
    n, nx, nu, ns = ocp.n_nodes, ocp.nx, ocp.nu, ocp.n_soft
    nv = nu + ns
    if not (compile and compiler() is not None):
        return _monolithic(ocp, regularisation)
    stage, terminal = _stage_functions(ocp, regularisation)
    stage, stage_compiled = compiled(stage)
    terminal, terminal_compiled = compiled(terminal)
    if not (stage_compiled and terminal_compiled):
        return _monolithic(ocp, regularisation)
    n_w = tr.w.shape[0]
    z, (gaps, jac, grad, hess, con), (grad_n, hess_n) = _over_the_horizon(ocp, stage, terminal)
    w, x0 = z[:n_w], z[n_w:n_w + nx]

    hessian = ca.diagcat(*ca.horzsplit(hess, nx + nv), hess_n)
    gradient = ca.vertcat(ca.vec(grad), grad_n)
    minus_eye = -ca.DM.eye(nx)
    soft = list(ocp.soft_states)
    selector = ca.DM.zeros(ns, nx + nv)
    for i, state in enumerate(soft):
        selector[i, state] = 1.0
        selector[i, nx + nu + i] = 1.0
    con_jacobian = ca.vertcat(selector, selector - 2 * ca.horzcat(ca.DM.zeros(ns, nx + nu),
                                                                   ca.DM.eye(ns))) if ns else None
    blocks, values = [], []
    jac_blocks = ca.horzsplit(jac, nx + nv)
    for k in range(n):
        left, right = k * (nx + nv), n_w - (k + 1) * (nx + nv) - nx
        blocks.append(ca.horzcat(ca.MX(nx, left), jac_blocks[k], minus_eye, ca.MX(nx, right)))
        values.append(gaps[:, k])
        if tr.ng[k]:
            blocks.append(ca.horzcat(ca.MX(2 * ns, left), con_jacobian,
                                     ca.MX(2 * ns, n_w - left - (nx + nv))))
            values.append(con[:, k])
    jacobian = ca.vertcat(*blocks)
    constraints = ca.vertcat(*values)
    lower = ca.vertcat(x0 - w[:nx], ca.DM(tr.w_lower[nx:]) - w[nx:])
    upper = ca.vertcat(x0 - w[:nx], ca.DM(tr.w_upper[nx:]) - w[nx:])
    # the finiteness check, over the stage blocks the assembled matrices are made of (a sum
    # over the assembled MX matrices is a dense product, far slower at the drone's N = 160)
    checksum = (ca.sum1(ca.vec(hess)) + ca.sum1(ca.vec(hess_n)) + ca.sum1(gradient)
                + ca.sum1(ca.vec(jac)) + ca.sum1(constraints))
    function = ca.Function("linearise", [z], [
        hessian, gradient, jacobian, ca.DM(tr.g_lower) - constraints,
        ca.DM(tr.g_upper) - constraints, lower, upper, checksum])
    return Linearisation(function, True), hessian.sparsity(), jacobian.sparsity()


def build_stage_blocks(ocp: OCP, regularisation: float = 0.0) -> ca.Function:
    """The Gauss–Newton QP's stage blocks as one function of ``z = [w, x0, θ, x_ref]``.

    Outputs, all dense: ``(gaps [nx, N], jac [nx, N·(nx+nv)], grad [nx+nv, N],
    hess [nx+nv, N·(nx+nv)], grad_N [nx], hess_N [nx, nx], checksum)`` — the blocks of
    :func:`build_linearisation`'s matrices before their assembly, for a QP solver that takes
    them stage by stage (:mod:`hypermpc.mpc._hpipm`, which compiles this function whole).
    """
    stage, terminal = _stage_functions(ocp, regularisation)
    z, (gaps, jac, grad, hess, _), (grad_n, hess_n) = _over_the_horizon(ocp, stage, terminal)
    outputs = [ca.densify(v) for v in (gaps, jac, grad, hess, grad_n, hess_n)]
    checksum = sum(ca.sum1(ca.vec(v)) for v in outputs)
    return ca.Function("hypermpc_stage_blocks", [z], [*outputs, checksum])


def _monolithic(ocp: OCP, regularisation: float) -> tuple[Linearisation, ca.Sparsity,
                                                          ca.Sparsity]:
    tr = ocp.transcription
    hessian, gradient = ca.hessian(tr.objective_rest, tr.w)
    if tr.residuals.shape[0]:  # least squares: the Gauss–Newton Hessian 2 JᵀJ
        jac_e = ca.jacobian(tr.residuals, tr.w)
        hessian = hessian + 2 * ca.mtimes(jac_e.T, jac_e)
        gradient = gradient + 2 * ca.mtimes(jac_e.T, tr.residuals)
    if regularisation > 0:
        hessian = hessian + regularisation * ca.SX.eye(tr.w.shape[0])
    jac = ca.jacobian(tr.constraints, tr.w)
    nx = ocp.nx
    x0 = ca.SX.sym("x0", nx)
    # QP bounds on the step Δw; node 0 is pinned to the measured state.
    lower = ca.vertcat(x0 - tr.w[:nx], ca.DM(tr.w_lower[nx:]) - tr.w[nx:])
    upper = ca.vertcat(x0 - tr.w[:nx], ca.DM(tr.w_upper[nx:]) - tr.w[nx:])
    # the sum of every entry is NaN/inf iff one entry is: a one-number finiteness check
    checksum = (ca.sum1(ca.vec(hessian)) + ca.sum1(gradient) + ca.sum1(ca.vec(jac))
                + ca.sum1(tr.constraints))
    # bounds on A·Δw: the gaps closed (−g), the soft-bound rows within their bounds
    function = ca.Function("linearise", [ca.vertcat(tr.w, x0, tr.theta, tr.x_ref)], [
        hessian, gradient, jac, ca.DM(tr.g_lower) - tr.constraints,
        ca.DM(tr.g_upper) - tr.constraints, lower, upper, checksum])
    return Linearisation(function, False), hessian.sparsity(), jac.sparsity()
