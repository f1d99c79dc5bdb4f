"""The multiple-shooting transcription of an :class:`~hypermpc.mpc.ocp.OCP` (its NLP in
CasADi SX, built once per OCP and shared by the solvers)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Transcription"]


@dataclass(frozen=True, eq=False)
class Transcription:
    """Decision vector ``w = [x_0, v_0, x_1, v_1, …, x_N]`` (the stage-wise order HPIPM needs).

    ``v_k = [u_k, s_k]``: the controls and the slacks of the soft states (no slacks without
    ``soft_states``).

    Attributes:
        w: decision variables, SX ``[n_w]``.
        theta: parameters, SX ``[P · rows]`` (row-major ``[rows, P]`` flattened).
        x_ref: references, SX ``[(N + 1) · nx]`` (row-major ``[N + 1, nx]`` flattened).
        gaps: shooting gaps ``F(x_k, u_k, θ_k) − x_{k+1}``, SX ``[N · nx]``.
        constraints: ``[gap_0, con_0, gap_1, con_1, …]``: the gaps with the soft-bound rows
            ``x_k + s_k``, ``x_k − s_k`` of each stage after its gap (equal to ``gaps``
            without soft states).
        g_lower, g_upper: bounds of ``constraints`` (0 on the gaps).
        ng: soft-bound rows per stage ``[N + 1]`` (HPIPM's general constraints).
        objective: scalar SX, the least-squares terms included.
        objective_rest: the objective without the least-squares terms.
        residuals: the least-squares residuals of every stage stacked (``√h_k``-scaled with
            ``cost_per_second``), SX ``[m · N]``.
        w_lower, w_upper: box on ``w`` without the initial-state constraint, ``[n_w]``.
    """

    w: ca.SX
    theta: ca.SX
    x_ref: ca.SX
    gaps: ca.SX
    constraints: ca.SX
    g_lower: np.ndarray
    g_upper: np.ndarray
    ng: tuple[int, ...]
    objective: ca.SX
    objective_rest: ca.SX
    residuals: ca.SX
    w_lower: np.ndarray
    w_upper: np.ndarray

    @staticmethod
    def build(ocp) -> Transcription:
        """The transcription of ``ocp`` (an :class:`~hypermpc.mpc.ocp.OCP`)."""
        n, nx, nu, p, ns = ocp.n_nodes, ocp.nx, ocp.nu, ocp.n_params, ocp.n_soft
        soft = list(ocp.soft_states)
        xs = [ca.SX.sym(f"x_{k}", nx) for k in range(n + 1)]
        us = [ca.SX.sym(f"u_{k}", nu) for k in range(n)]
        ss = [ca.SX.sym(f"s_{k}", ns) for k in range(n)]
        theta = ca.SX.sym("theta", p, ocp.n_theta_rows)
        x_ref = ca.SX.sym("x_ref", nx, n + 1)
        gaps, rows, g_lower, g_upper, ng = [], [], [], [], []
        objective, residuals = 0, []
        lower, upper = ocp.x_lower[soft], ocp.x_upper[soft]
        for k in range(n):
            th = theta[:, k if ocp.stage_parameters else 0]
            gap = ocp.stage_step(k, xs[k], us[k], th) - xs[k + 1]
            gaps.append(gap)
            rows.append(gap)
            g_lower.append(np.zeros(nx))
            g_upper.append(np.zeros(nx))
            cost = ocp.stage_cost(xs[k], us[k], x_ref[:, k])
            # × h_k only with cost_per_second (1.0 · cost would change the expression)
            objective += float(ocp.intervals[k]) * cost if ocp.cost_per_second else cost
            e, _ = ocp.residual_terms(xs[k], us[k], x_ref[:, k])
            residuals.append(np.sqrt(float(ocp.intervals[k])) * e if ocp.cost_per_second
                             else e)
            soft_node = ns > 0 and k >= ocp.soft_from_node
            if soft_node:
                x_soft = xs[k][soft]
                rows.append(ca.vertcat(x_soft + ss[k], x_soft - ss[k]))
                g_lower.append(np.concatenate([lower, np.full(ns, -np.inf)]))
                g_upper.append(np.concatenate([np.full(ns, np.inf), upper]))
                objective += ocp.soft_l1 * ca.sum1(ss[k]) + ocp.soft_l2 * ca.sumsqr(ss[k])
            ng.append(2 * ns if soft_node else 0)
        ng.append(0)
        objective += ocp.terminal_cost(xs[n], x_ref[:, n])
        w = ca.vertcat(*[v for k in range(n) for v in (xs[k], us[k], ss[k])], xs[n])
        w_lower, w_upper = [], []
        for k in range(n):
            x_lo, x_up = ocp.x_lower.copy(), ocp.x_upper.copy()
            slack_up = np.zeros(ns)
            if k == 0:  # fixed to x0 by the solvers; the state box starts at node 1
                x_lo[:], x_up[:] = -np.inf, np.inf
            elif ng[k]:
                x_lo[soft], x_up[soft] = -np.inf, np.inf
                slack_up[:] = np.inf
            w_lower.append(np.concatenate([x_lo, ocp.u_lower, np.zeros(ns)]))
            w_upper.append(np.concatenate([x_up, ocp.u_upper, slack_up]))
        w_lower.append(ocp.x_lower)
        w_upper.append(ocp.x_upper)
        arrays = [np.concatenate(a) for a in (w_lower, w_upper, g_lower, g_upper)]
        for arr in arrays:
            arr.setflags(write=False)
        residuals = ca.vertcat(*residuals)
        return Transcription(w, ca.vec(theta), ca.vec(x_ref), ca.vertcat(*gaps),
                              ca.vertcat(*rows), arrays[2], arrays[3], tuple(ng),
                              ca.SX(objective) + ca.sumsqr(residuals), ca.SX(objective),
                              residuals, arrays[0], arrays[1])
