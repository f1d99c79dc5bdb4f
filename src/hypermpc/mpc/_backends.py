"""The iteration backends behind :class:`~hypermpc.mpc.solver.MPCSolver`.

Each backend is built once from an :class:`~hypermpc.mpc.ocp.OCP` and has one method,
``iterate(w, x0, theta, x_ref) -> (w, status, iterations, counts, message)``, on the stacked
decision vector ``w`` of the transcription. Why these solvers and settings:
``docs/decisions.md`` (HyperMPC and the swing-up).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from hypermpc.mpc._hpipm import HpipmOcpQP, library
from hypermpc.mpc._linearise import build_linearisation
from hypermpc.mpc.ocp import OCP

__all__ = ["GaussNewtonSQP", "Ipopt", "kkt_residual", "HPIPM_DEFAULTS", "HPIPM_RETRY",
           "QP_SILENT"]

HPIPM_STATUS = {0: "solved", 1: "maximum number of iterations reached",
                2: "minimum step length reached", 3: "NaN in the computations",
                4: "inconsistent equality constraints"}

HPIPM_DEFAULTS = {"inf": 1e6, "hpipm": {"mode": "speed", "iter_max": 50}}
"""HPIPM settings for the real-time iteration (measurements: ``docs/decisions.md``).

CasADi passes every variable to HPIPM as a box constraint and replaces ±inf by ``inf``;
with its default 1e8 the huge slacks stall the interior point; 1e6 bounds only the QP
*step*. ``speed`` and ``balance`` check all four KKT residuals (stationarity, equality,
inequality, complementarity) before they report success. ``speed_abs`` (the fastest mode, our
first default) checks only the complementarity: on swing-up QPs it reported success at
points far from stationary (see :func:`kkt_residual`), i.e. wrong steps. ``speed`` solves the
same QPs to residuals small enough for the real-time iteration and stops at its iteration
limit less often than ``speed_abs`` on the hardest ones; ``balance`` (iterative refinement)
reaches smaller residuals the RTI does not need, at a higher cost. ``iter_max`` 50 is acados'
default.
"""


HPIPM_RETRY = {"hpipm": {"mode": "robust", "iter_max": 100}}
"""Settings of the second attempt at a QP that did not converge in ``speed`` mode.

On the pendulum swing-up, the QPs that ``speed`` mode left at its iteration limit were solved
by ``robust`` (and ``balance``) mode to the solution IPOPT finds, while more ``speed``
iterations did not help. ``robust`` costs more per iteration than ``speed`` and few steps need
it, so it is the retry, not the default (``docs/decisions.md``, "QP solver settings").
"""


QP_SILENT = {"hpipm": {}, "qrqp": {"print_iter": False, "print_header": False,
                                   "print_info": False},
             "osqp": {"osqp": {"verbose": False}}, "daqp": {}, "piqp": {}}
"""Per-plugin options that keep the QP solvers quiet (each one spells it differently)."""


def last_line(err: Exception) -> str:
    """CasADi's errors end with the informative line after a stack of call sites."""
    lines = [line for line in str(err).splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__


def kkt_residual(h, g, a, lba, uba, lbx, ubx, x, lam_a, lam_x, inf: float = np.inf) -> float:
    """Relative KKT residual of a point of ``min ½xᵀHx + gᵀx s.t. lba ≤ Ax ≤ uba, lbx ≤ x ≤ ubx``.

    CasADi's multiplier convention: ``Hx + g + Aᵀλ_a + λ_x = 0`` with ``λ > 0`` on an upper
    and ``< 0`` on a lower bound. Returns the largest of the stationarity residual over
    ``max(1, ‖g‖∞)``, the constraint and bound violations over ``max(1, ‖finite lba, uba‖∞)``
    and the complementarity ``|λ_i|·slack_i`` (bounds beyond ``±inf`` are taken at ``±inf``,
    as the QP solver saw them). Sparse CasADi matrices and vectors or NumPy arrays.
    """
    def vec(v):
        return np.asarray(ca.DM(v)).ravel()

    def norm(v):
        return np.max(np.abs(v), initial=0.0)

    h, a = ca.DM(h), ca.DM(a)
    g, x, lam_a, lam_x = (vec(v) for v in (g, x, lam_a, lam_x))
    lba, uba = np.maximum(vec(lba), -inf), np.minimum(vec(uba), inf)
    lbx, ubx = np.maximum(vec(lbx), -inf), np.minimum(vec(ubx), inf)
    hx, ax, atl = (vec(v) for v in (ca.mtimes(h, x), ca.mtimes(a, x), ca.mtimes(a.T, lam_a)))
    stationarity = norm(hx + g + atl + lam_x) / max(1.0, norm(g))
    bounds = np.concatenate([lba, uba])
    scale = max(1.0, norm(bounds[np.abs(bounds) < inf]))
    violation = max(np.max(lba - ax, initial=0.0), np.max(ax - uba, initial=0.0),
                    np.max(lbx - x, initial=0.0), np.max(x - ubx, initial=0.0)) / scale

    def complementarity(lam, value, lower, upper):
        active = lam != 0  # an inactive infinite bound contributes 0, not 0·inf
        gap = np.where(lam > 0, upper - value, value - lower)[active]
        return np.max(np.abs(lam[active] * gap), initial=0.0)

    residual = max(stationarity, violation, complementarity(lam_x, x, lbx, ubx),
                   complementarity(lam_a, ax, lba, uba))
    return float(residual) if np.isfinite(residual) else np.inf


COND_BLOCK = 8
"""Stages per condensed stage of the default partial condensing (``qp_cond_n="auto"``).

Measured with the direct HPIPM interface (``docs/decisions.md``, "Partial condensing"; the
pendulum's with ``python benchmarks/mpc.py --condensing``): blocks of 4–9 stages were the
fastest for the pendulum at N = 80 and 350 (3 states, one control) and for the drone at
N = 160 (13 states, 4 controls); no condensing, and much longer blocks, were slower.
"""


def auto_cond_n(n_nodes: int) -> int | None:
    """The default partial-condensing horizon: ``⌈N / COND_BLOCK⌉`` stages (None below
    two blocks)."""
    return -(-n_nodes // COND_BLOCK) if n_nodes >= 2 * COND_BLOCK else None


class GaussNewtonSQP:
    """Full-step Gauss–Newton SQP on the transcription; the QP in the step ``Δw``."""

    def __init__(self, ocp: OCP, max_iter: int, tol: float, must_converge: bool,
                 qp_solver: str = "hpipm", qp_options: dict | None = None,
                 hessian_regularisation: float = 0.0, qp_accept_tol: float = 0.0,
                 qp_retry: dict | bool = True, compile: bool = True,
                 qp_budget: int | None = None, qp_interface: str = "auto",
                 qp_cond_n: int | str | None = "auto"):
        if max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {max_iter}")
        if hessian_regularisation < 0:
            raise ValueError(f"hessian_regularisation must be >= 0, got "
                             f"{hessian_regularisation}")
        if qp_solver not in QP_SILENT or not ca.has_conic(qp_solver):
            raise ValueError(f"qp_solver {qp_solver!r} is not available; choose from "
                             f"{[s for s in QP_SILENT if ca.has_conic(s)]}")
        if not qp_accept_tol >= 0:
            raise ValueError(f"qp_accept_tol must be >= 0 (0: never accept an unconverged QP "
                             f"step), got {qp_accept_tol}")
        if qp_budget is not None and (isinstance(qp_budget, bool) or not isinstance(
                qp_budget, int | np.integer) or qp_budget < 1):
            raise ValueError(f"qp_budget must be a number of QP iterations >= 1 (None: no "
                             f"budget), got {qp_budget!r}")
        if qp_budget is not None and qp_solver != "hpipm":
            raise ValueError("qp_budget needs qp_solver='hpipm' (its iteration limit)")
        if qp_interface not in ("auto", "direct", "casadi"):
            raise ValueError(f"qp_interface must be 'auto', 'direct' or 'casadi', got "
                             f"{qp_interface!r}")
        if qp_interface == "direct" and qp_solver != "hpipm":
            raise ValueError("qp_interface='direct' is HPIPM's: it needs qp_solver='hpipm'")
        if not (qp_cond_n is None or qp_cond_n == "auto" or (
                isinstance(qp_cond_n, int | np.integer) and not isinstance(qp_cond_n, bool)
                and qp_cond_n >= 1)):
            raise ValueError(f"qp_cond_n must be a number of condensed stages >= 1, 'auto' "
                             f"or None (no condensing), got {qp_cond_n!r}")
        if qp_cond_n == "auto":
            qp_cond_n = auto_cond_n(ocp.n_nodes)
        self.budget = None if qp_budget is None else int(qp_budget)
        self.max_iter, self.tol, self.must_converge = max_iter, tol, must_converge
        self.accept_tol = qp_accept_tol
        tr = ocp.transcription
        n_w = tr.w.shape[0]
        self.n_w = n_w
        options: dict[str, Any] = {"error_on_fail": False, **QP_SILENT[qp_solver]}
        if qp_solver == "hpipm":
            n = ocp.n_nodes
            # The stage dimensions let HPIPM run its Riccati recursion (w is ordered
            # [x0, v0, x1, v1, …, xN] with v = [u, slacks], the constraints [gap0, con0,
            # gap1, con1, …] with the soft-bound rows as general constraints).
            options.update(N=n, nx=[ocp.nx] * (n + 1), nu=[ocp.nu + ocp.n_soft] * n + [0],
                           ng=list(tr.ng), **HPIPM_DEFAULTS)
        options.update(qp_options or {})
        if self.budget is not None:  # the budget is the QP's iteration limit, with no retry
            options["hpipm"] = {**options.get("hpipm", {}), "iter_max": self.budget}
            qp_retry = False
        self.inf = float(options.get("inf", 1e8)) if qp_solver == "hpipm" else np.inf
        if qp_retry is True:
            qp_retry = HPIPM_RETRY if qp_solver == "hpipm" else {}
        if qp_retry is not False and not isinstance(qp_retry, dict):
            raise TypeError(f"qp_retry must be a dict of QP options, True (the default retry) "
                            f"or False (no retry), got {qp_retry!r}")
        self.direct = None
        if qp_solver == "hpipm" and qp_interface != "casadi":
            self.direct, why = self._direct(ocp, options, qp_retry, hessian_regularisation,
                                            compile, qp_cond_n)
            if self.direct is None and qp_interface == "direct":
                raise ValueError(f"qp_interface='direct': {why}")
        self.interface = "direct" if self.direct is not None else "casadi"
        self.retry_direct = bool(qp_retry)
        if self.direct is not None:
            return
        # the QP's Hessian, gradient, constraint Jacobian and bounds in one function of one
        # stacked input z = [w, x0, θ, x_ref], per-stage blocks as native code when possible
        self.linearise, h_sparsity, a_sparsity = build_linearisation(
            ocp, hessian_regularisation, compile)
        structure = {"h": h_sparsity, "a": a_sparsity}
        self.qp = ca.conic("mpc_qp", qp_solver, structure, options)
        # The retry: the same QP again with more careful settings when the first solve did
        # not converge (built once here, used only then).
        self.retry_qp = None
        if qp_retry:
            retry_options = dict(options)
            for key, value in qp_retry.items():
                merged = {**retry_options[key], **value} if isinstance(value, dict) and \
                    isinstance(retry_options.get(key), dict) else value
                retry_options[key] = merged
            self.retry_qp = ca.conic("mpc_qp_retry", qp_solver, structure, retry_options)

    @staticmethod
    def _direct(ocp, options, qp_retry, regularisation, compile, cond_n):
        """``(HPIPM's direct interface, "")`` or ``(None, why it cannot be used)``."""
        lib, why = library()
        if lib is None or not compile:
            return None, why or "compile=False (the direct interface is native code)"
        extra = set(options) - {"error_on_fail", "hpipm", "N", "nx", "nu", "ng", "inf",
                                *QP_SILENT["hpipm"]}
        settings = []
        for layer in (options, {**options, "hpipm": {**options.get("hpipm", {}),
                                                     **(qp_retry or {}).get("hpipm", {})}}):
            hpipm = dict(layer.get("hpipm", {}))
            unknown = set(hpipm) - {"mode", "iter_max"}
            if extra or unknown:
                return None, (f"options {sorted(extra | unknown)} exist only in CasADi's "
                              f"interface")
            settings.append((str(hpipm.get("mode", "speed")), int(hpipm.get("iter_max", 50))))
        try:
            return HpipmOcpQP(ocp, settings, cond_n, regularisation), ""
        except RuntimeError as err:
            return None, str(err)

    def _solve_direct(self, z, w, x0, counts):
        """The direct interface's QP step: ``(step, converged, words, residual)`` or None
        when the linearisation is not finite."""
        qp = self.direct
        if not qp.linearise(z):
            return None
        step, code, residual = qp.step(w, x0, 0)
        converged = code == 0 and bool(np.isfinite(step).all())
        words = "solved" if converged else HPIPM_STATUS.get(code, str(code))
        if converged:
            residual = 0.0
        elif self.retry_direct and not residual <= self.accept_tol:
            counts["retried"] += 1
            retry, retry_code, retry_residual = qp.step(w, x0, 1)
            retry_converged = retry_code == 0 and bool(np.isfinite(retry).all())
            words = f"{words}; retry: " + (
                "solved" if retry_converged else HPIPM_STATUS.get(retry_code, str(retry_code)))
            if retry_converged or retry_residual < residual:  # the better of the two
                step, converged = retry, retry_converged
                residual = 0.0 if retry_converged else retry_residual
        return step, converged, words, residual

    def _solve_qp(self, qp, data):
        """One QP solve: ``(solution, converged, words)``; CasADi input errors propagate."""
        sol = qp(**data)
        stats = qp.stats()
        if stats["success"]:
            return sol, True, "solved"
        code = stats.get("return_status")
        return sol, False, HPIPM_STATUS.get(code, str(code)) if isinstance(code, int) else code

    def iterate(self, w, x0, theta, x_ref):
        """Run the SQP from ``w``; returns ``(w, status, iterations, counts, message)``.

        ``counts`` is ``{"inexact": …, "retried": …}``: QP steps taken unconverged under
        ``qp_accept_tol`` and QPs solved again with the retry settings.
        """
        z = np.concatenate([w, x0, theta, x_ref])
        counts = {"inexact": 0, "retried": 0}
        for it in range(1, self.max_iter + 1):
            if self.direct is not None:
                solved = self._solve_direct(z, w, x0, counts)
            else:
                try:
                    solved = self._solve_casadi(z, counts)
                except RuntimeError as err:  # CasADi's input checks (e.g. lbx > ubx)
                    return w, "solver_failure", it, counts, last_line(err)
            if solved is None:
                return w, "non_finite", it, counts, (
                    "NaN or inf in the model, cost or derivatives at the current iterate; "
                    "check θ and the warm start")
            step, converged, words, residual = solved
            if not converged:
                if self.budget is not None and words == HPIPM_STATUS[1] \
                        and not residual <= self.accept_tol:
                    if not np.isfinite(step).all():
                        return w, "non_finite", it, counts, "NaN or inf in the QP step"
                    # the step the QP reached within its budget: the best this call has
                    return w + step, "over_budget", it, counts, (
                        f"QP stopped at its budget of {self.budget} iterations (KKT residual "
                        f"{residual:.1e}); its iterate was taken")
                if not residual <= self.accept_tol:
                    return w, "solver_failure", it, counts, (
                        f"QP solver failed: {words} (KKT residual {residual:.1e})")
                counts["inexact"] += 1
            if not np.isfinite(step).all():
                return w, "non_finite", it, counts, "NaN or inf in the QP step"
            w = w + step
            z[:self.n_w] = w
            if self.must_converge and np.max(np.abs(step), initial=0.0) <= self.tol:
                return w, "success", it, counts, f"converged: step <= {self.tol:g}"
        if self.must_converge:
            return w, "iteration_limit", self.max_iter, counts, (
                f"no convergence in max_iter = {self.max_iter} SQP iterations")
        return w, "success", self.max_iter, counts, f"{self.max_iter} real-time iteration(s)"

    def _solve_casadi(self, z, counts):
        """CasADi's QP step: ``(step, converged, words, residual)`` or None when the
        linearisation is not finite."""
        hessian, gradient, jac, g_lower, g_upper, lower, upper, checksum = self.linearise(z)
        if not np.isfinite(float(checksum)):
            return None
        data = dict(h=hessian, g=gradient, a=jac, lba=g_lower, uba=g_upper, lbx=lower,
                    ubx=upper)
        sol, converged, words = self._solve_qp(self.qp, data)
        residual = 0.0 if converged else self._residual(data, sol)
        if not converged and self.retry_qp is not None and not residual <= self.accept_tol:
            counts["retried"] += 1
            retry, converged, retry_words = self._solve_qp(self.retry_qp, data)
            words = f"{words}; retry: {retry_words}"
            retry_residual = 0.0 if converged else self._residual(data, retry)
            if converged or retry_residual < residual:  # the better of the two
                sol, residual = retry, retry_residual
        return np.asarray(sol["x"]).ravel(), converged, words, residual

    def _residual(self, data, sol) -> float:
        return kkt_residual(data["h"], data["g"], data["a"], data["lba"], data["uba"],
                             data["lbx"], data["ubx"], sol["x"], sol["lam_a"], sol["lam_x"],
                             self.inf)


IPOPT_STATUS = {"Solve_Succeeded": "success", "Solved_To_Acceptable_Level": "success",
                "Maximum_Iterations_Exceeded": "iteration_limit",
                "Maximum_CpuTime_Exceeded": "iteration_limit",
                "Infeasible_Problem_Detected": "infeasible"}


class Ipopt:
    """IPOPT with the exact Hessian on the same transcription (the converged reference)."""

    def __init__(self, ocp: OCP, ipopt_options: dict | None = None):
        tr = ocp.transcription
        self.nx = ocp.nx
        self.n_theta = tr.theta.shape[0]
        self.g_lower, self.g_upper = tr.g_lower, tr.g_upper
        # Silence everything: IPOPT's banner and log, CasADi's timing table, its warnings
        # on NaN evaluations (reported in the status instead) and the parameter multipliers
        # nobody reads (their evaluation warns when the NLP failed).
        options = {"print_time": False, "error_on_fail": False, "show_eval_warnings": False,
                   "calc_lam_p": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
        options.update({f"ipopt.{k}": v for k, v in (ipopt_options or {}).items()})
        nlp = {"x": tr.w, "p": ca.vertcat(tr.theta, tr.x_ref), "f": tr.objective,
               "g": tr.constraints}
        self.nlp = ca.nlpsol("mpc_ipopt", "ipopt", nlp, options)
        self.w_lower, self.w_upper = tr.w_lower, tr.w_upper

    def iterate(self, w, x0, theta, x_ref):
        """Solve from the primal guess ``w``; returns ``(w, status, iterations, {}, message)``."""
        lower, upper = self.w_lower.copy(), self.w_upper.copy()
        lower[:self.nx] = upper[:self.nx] = x0
        try:
            sol = self.nlp(x0=w, p=np.concatenate([theta, x_ref]), lbx=lower, ubx=upper,
                           lbg=self.g_lower, ubg=self.g_upper)
        except RuntimeError as err:  # CasADi's input checks and evaluation errors
            return w, "solver_failure", 0, {}, last_line(err)
        stats = self.nlp.stats()
        ipopt_status = str(stats.get("return_status", "unknown"))
        status = IPOPT_STATUS.get(ipopt_status, "solver_failure")
        w_new = np.asarray(sol["x"]).ravel()
        return w_new, status, int(stats.get("iter_count", 0)), {}, f"IPOPT: {ipopt_status}"
