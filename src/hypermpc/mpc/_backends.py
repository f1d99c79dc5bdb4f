"""The iteration backends behind :class:`~hypermpc.mpc.solver.MPCSolver`.

Each backend is built once from an :class:`~hypermpc.mpc.ocp.OCP` and its settings
(:mod:`hypermpc.mpc.options`) and has one method, ``iterate(w, x0, theta, x_ref) ->``
:class:`Iterate`, on the stacked decision vector ``w`` of the transcription. Why these
solvers and settings: ``docs/decisions.md`` (HyperMPC and the swing-up).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from hypermpc.mpc._qp import QPInputError, QPResult, QPSolver, build_qp, kkt_residual, last_line
from hypermpc.mpc.ocp import OCP
from hypermpc.mpc.options import (
    COND_BLOCK,
    HPIPM_DEFAULTS,
    HPIPM_RETRY,
    QP_SILENT,
    GaussNewtonOptions,
    IpoptOptions,
    SQPOptions,
    auto_cond_n,
)
from hypermpc.mpc.status import HpipmStatus, Status

__all__ = ["GaussNewtonSQP", "Ipopt", "Iterate", "kkt_residual", "auto_cond_n", "COND_BLOCK",
           "HPIPM_DEFAULTS", "HPIPM_RETRY", "QP_SILENT"]


@dataclass(frozen=True)
class Iterate:
    """What one backend call gives :class:`~hypermpc.mpc.solver.MPCSolver`.

    Attributes:
        w: the new iterate (on failure: the one the failure was found at).
        status: the outcome.
        iterations: SQP or IPOPT iterations.
        message: the solver's own words.
        inexact_qp: QP steps taken unconverged under ``qp_accept_tol``.
        qp_retries: QPs solved again with the retry settings.
        qp_iterations: the QP solver's iterations, summed over the call's QPs.
        kkt_residual: the relative KKT residual of the last QP step (0 when the QP solver
            converged; NaN for IPOPT).
    """

    w: np.ndarray
    status: Status
    iterations: int
    message: str
    inexact_qp: int = 0
    qp_retries: int = 0
    qp_iterations: int = 0
    kkt_residual: float = float("nan")


class GaussNewtonSQP:
    """Full-step Gauss–Newton SQP on the transcription; the QP in the step ``Δw``.

    The QP (:func:`~hypermpc.mpc._qp.build_qp`) is HPIPM's direct interface or CasADi's;
    the retry of a QP that did not converge, the budget and the acceptance of an
    unconverged step are decided here, the same for both.
    """

    def __init__(self, ocp: OCP, options: GaussNewtonOptions):
        self.options = options
        self.must_converge = isinstance(options, SQPOptions)
        self.max_iter, self.tol = options.max_iter, getattr(options, "tol", 0.0)
        self.accept_tol = options.qp_accept_tol
        self.budget = options.qp_budget
        self.step_length = float(options.step_length)
        self.n_w = ocp.transcription.w.shape[0]
        self.qp: QPSolver = build_qp(ocp, options)

    @property
    def interface(self) -> str:
        """``"direct"`` or ``"casadi"``: the QP interface in use."""
        return self.qp.interface.value

    def _step(self, w, x0, tally: dict) -> QPResult:
        """The QP's step at the last linearisation, retried once with the careful settings
        when it did not converge and is not acceptable; the better of the two attempts."""
        first = self.qp.solve(w, x0)
        tally["qp_iterations"] += first.iterations
        if first.converged or not self.qp.has_retry or first.residual <= self.accept_tol:
            return first
        tally["qp_retries"] += 1
        second = self.qp.solve(w, x0, retry=True)
        tally["qp_iterations"] += second.iterations
        better = second if second.converged or second.residual < first.residual else first
        return replace(better, words=f"{first.words}; retry: {second.words}")

    def iterate(self, w, x0, theta, x_ref) -> Iterate:
        """Run the SQP from ``w``."""
        z = np.concatenate([w, x0, theta, x_ref])
        tally = {"inexact_qp": 0, "qp_retries": 0, "qp_iterations": 0}

        def out(w_out, status, it, message, residual=float("nan")):
            return Iterate(w_out, status, it, message, kkt_residual=residual, **tally)

        residual = 0.0
        for it in range(1, self.max_iter + 1):
            if not self.qp.linearise(z):
                return out(w, Status.NON_FINITE, it, "NaN or inf in the model, cost or "
                           "derivatives at the current iterate; check θ and the warm start")
            try:
                qp = self._step(w, x0, tally)
            except QPInputError as err:
                return out(w, Status.SOLVER_FAILURE, it, str(err))
            step, residual = qp.step, qp.residual
            if not qp.converged:
                if self.budget is not None and qp.code is HpipmStatus.MAX_ITER \
                        and not residual <= self.accept_tol:
                    if not np.isfinite(step).all():
                        return out(w, Status.NON_FINITE, it, "NaN or inf in the QP step",
                                   residual)
                    # the step the QP reached within its budget: the best this call has
                    return out(w + self.step_length * step, Status.OVER_BUDGET, it,
                               f"QP stopped at its budget of {self.budget} iterations (KKT "
                               f"residual {residual:.1e}); its iterate was taken", residual)
                if not residual <= self.accept_tol:
                    return out(w, Status.SOLVER_FAILURE, it, f"QP solver failed: {qp.words} "
                               f"(KKT residual {residual:.1e})", residual)
                tally["inexact_qp"] += 1
            if not np.isfinite(step).all():
                return out(w, Status.NON_FINITE, it, "NaN or inf in the QP step", residual)
            w = w + self.step_length * step
            z[:self.n_w] = w
            if self.must_converge and np.max(np.abs(step), initial=0.0) <= self.tol:
                return out(w, Status.SUCCESS, it, f"converged: step <= {self.tol:g}", residual)
        if self.must_converge:
            return out(w, Status.ITERATION_LIMIT, self.max_iter,
                       f"no convergence in max_iter = {self.max_iter} SQP iterations", residual)
        return out(w, Status.SUCCESS, self.max_iter, f"{self.max_iter} real-time "
                   "iteration(s)", residual)


IPOPT_STATUS = {"Solve_Succeeded": Status.SUCCESS,
                "Solved_To_Acceptable_Level": Status.SUCCESS,
                "Maximum_Iterations_Exceeded": Status.ITERATION_LIMIT,
                "Maximum_CpuTime_Exceeded": Status.ITERATION_LIMIT,
                "Infeasible_Problem_Detected": Status.INFEASIBLE}
"""IPOPT's return codes (``stats()["return_status"]``, its documented names) as statuses;
any other is a ``SOLVER_FAILURE``."""


class Ipopt:
    """IPOPT with the exact Hessian on the same transcription (the converged reference)."""

    interface = "ipopt"

    def __init__(self, ocp: OCP, options: IpoptOptions):
        tr = ocp.transcription
        self.nx = ocp.nx
        self.n_theta = tr.theta.shape[0]
        self.g_lower, self.g_upper = tr.g_lower, tr.g_upper
        # Silence everything: IPOPT's banner and log, CasADi's timing table, its warnings
        # on NaN evaluations (reported in the status instead) and the parameter multipliers
        # nobody reads (their evaluation warns when the NLP failed).
        settings = {"print_time": False, "error_on_fail": False, "show_eval_warnings": False,
                    "calc_lam_p": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
        settings.update({f"ipopt.{k}": v for k, v in options.ipopt_options.items()})
        nlp = {"x": tr.w, "p": ca.vertcat(tr.theta, tr.x_ref), "f": tr.objective,
               "g": tr.constraints}
        self.nlp = ca.nlpsol("mpc_ipopt", "ipopt", nlp, settings)
        self.w_lower, self.w_upper = tr.w_lower, tr.w_upper

    def iterate(self, w, x0, theta, x_ref) -> Iterate:
        """Solve from the primal guess ``w``."""
        lower, upper = self.w_lower.copy(), self.w_upper.copy()
        lower[:self.nx] = upper[:self.nx] = x0
        try:
            sol = self.nlp(x0=w, p=np.concatenate([theta, x_ref]), lbx=lower, ubx=upper,
                           lbg=self.g_lower, ubg=self.g_upper)
        except RuntimeError as err:  # CasADi's input checks and evaluation errors
            return Iterate(w, Status.SOLVER_FAILURE, 0, last_line(err))
        stats = self.nlp.stats()
        ipopt_status = str(stats.get("return_status", "unknown"))
        status = IPOPT_STATUS.get(ipopt_status, Status.SOLVER_FAILURE)
        w_new = np.asarray(sol["x"]).ravel()
        return Iterate(w_new, status, int(stats.get("iter_count", 0)), f"IPOPT: {ipopt_status}")
