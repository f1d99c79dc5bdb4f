"""Build an :class:`OCP` once into a solver, then call it every control step.

Methods (``build_solver(ocp, method=...)``):

``"rti"`` (default, real time)
    Real-time iteration: one Gauss–Newton SQP step per call from the warm start (by default
    the previous plan shifted by one step). The QP is solved by HPIPM, a Riccati-based
    interior-point solver that exploits the stage structure of the multiple-shooting QP
    (cost linear in ``N``). The Gauss–Newton Hessian is the Hessian of the cost alone, which
    is exact for quadratic costs and never needs multipliers; one step solves a
    linear-quadratic problem exactly. All linearisations are one CasADi SX function of the
    whole horizon, built once.

    Why this solver: the candidates from the CasADi wheel, timed by
    ``python benchmarks/mpc.py --candidates`` (pendulum, N = 80, constant θ, closed loop,
    median ms per step on the shared 2-core CPU; in brackets the largest closed-loop state
    deviation from the converged IPOPT loop): Gauss–Newton RTI + HPIPM 0.82 (1e-8);
    + PIQP 0.95 (1e-8); + OSQP 1.7 (5e-5, ADMM accuracy); + qrqp 8.9 (1e-8); ``sqpmethod``
    + HPIPM with 1 iteration 1.25 (1e-8, the generic NLP-solver overhead per call);
    FATROP with 1 / 3 iterations 1.7 / 2.3 (8e-3 / 1e-3: an interior-point NLP solver
    does not warm-start within so few iterations); IPOPT 6.6. HPIPM is the fastest
    correct one, and its Riccati recursion keeps the cost linear in ``N``. (These figures
    used HPIPM's ``speed_abs`` mode; the default is now ``speed``, see
    ``_HPIPM_DEFAULTS``.)
``"sqp"``
    The same Gauss–Newton SQP with full steps, iterated until the step is below ``tol``
    (default 1e-8, infinity norm); reaching ``max_iter`` (default 50) is a failure.
``"ipopt"``
    IPOPT with the exact Hessian on the same transcription, fully converged: the reference.

Every call returns a :class:`SolveStatus`. On failure (QP/NLP solver failure, NaN/inf in
the result, iteration limit of ``"sqp"``/``"ipopt"``) the returned plan is the warm start
(the shifted previous plan by default), so a controller can keep applying its open-loop
continuation, or, with ``raise_on_failure=True``, :class:`MPCSolveError` is raised.
A QP that does not converge is solved once more with careful settings (``qp_retry``, by
default HPIPM's ``robust`` mode with 100 iterations) before the call counts as failed; a
failed QP's message carries the KKT residual of the point the QP solver stopped at.

``qp_accept_tol`` (``"rti"``/``"sqp"``, default 0: off) accepts a QP step that the QP solver
did not declare converged (HPIPM's iteration or step-length limit) when its relative KKT
residual, checked here, is at most this value; such calls count ``SolveStatus.inexact_qp``.
acados' SQP takes an iteration-limited QP step without a check. Off by default because it
needs a well-posed QP: on the pendulum swing-up with a *hard* torque bound it made control
worse (the unconverged steps had the right first control, 1e-8 from the exact QP solution,
but exploding states late in the horizon, which then warm-started the next step: HyperPM 0 of
20 swing-ups with 1e-5 against 12 of 20 with the shifted-plan fallback); with the soft torque
bound (OCP ``soft_states``) the swing-up uses 1e-6.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from hypermpc.mpc.ocp import OCP

__all__ = ["Plan", "SolveStatus", "MPCSolveError", "MPCSolver", "build_solver", "METHODS"]

METHODS = ("rti", "sqp", "ipopt")
"""Solver methods accepted by :func:`build_solver`."""

_HPIPM_STATUS = {0: "solved", 1: "maximum number of iterations reached",
                 2: "minimum step length reached", 3: "NaN in the computations",
                 4: "inconsistent equality constraints"}

_HPIPM_DEFAULTS = {"inf": 1e6, "hpipm": {"mode": "speed", "iter_max": 50}}
"""HPIPM settings, measured on the pendulum OCP (see the module docstring).

CasADi passes every variable to HPIPM as a box constraint and replaces ±inf by ``inf``;
with its default 1e8 the huge slacks stall the interior point; 1e6 bounds only the QP
*step*. ``speed`` and ``balance`` check all four KKT residuals (stationarity, equality,
inequality, complementarity) before they report success. ``speed_abs`` (the fastest mode, our
default until 2026-12-15) checks only the complementarity: on swing-up QPs (N = 350) it
reported success with relative stationarity residuals of 1e-4 … 1e6 (see
:func:`_kkt_residual`), i.e. wrong steps; on the same QPs ``speed`` stayed below 4e-7 and
``balance`` (iterative refinement) below 2e-8 at ≈ 1.25× the time of ``speed``; ``speed``
also stopped at its iteration limit less often on the hardest QPs. ``iter_max`` 50 is acados'
default.
"""


_HPIPM_RETRY = {"hpipm": {"mode": "robust", "iter_max": 100}}
"""Settings of the second attempt at a QP that did not converge in ``speed`` mode.

On the pendulum swing-up with the soft torque bound, every QP that ``speed`` mode left at its
50-iteration limit (relative KKT residuals 6e-4 … 26) was solved by ``robust`` (and
``balance``) mode in 15–33 iterations to residuals ≤ 2e-8, the same solution IPOPT finds;
``speed`` with 200 iterations still failed on half of them. ``robust`` costs ≈ 2× ``speed``
per iteration, so it is the retry, not the default: the retry is needed on ≈ 1 % of steps.
"""


_QP_SILENT = {"hpipm": {}, "qrqp": {"print_iter": False, "print_header": False,
                                    "print_info": False},
              "osqp": {"osqp": {"verbose": False}}, "daqp": {}, "piqp": {}}
"""Per-plugin options that keep the QP solvers quiet (each one spells it differently)."""


@dataclass(frozen=True, eq=False)
class Plan:
    """A state and control trajectory over the horizon.

    Attributes:
        x: ``[N + 1, nx]`` states at the nodes (row 0 is the initial state).
        u: ``[N, nu]`` controls, ``u[k]`` held over interval ``k``.
    """

    x: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        x = np.array(self.x, dtype=float)
        u = np.array(self.u, dtype=float)
        if x.ndim != 2 or u.ndim != 2 or x.shape[0] != u.shape[0] + 1:
            raise ValueError(f"Plan: expected x [N + 1, nx] and u [N, nu], got x {x.shape} "
                             f"and u {u.shape}")
        x.setflags(write=False)
        u.setflags(write=False)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)

    @property
    def n_nodes(self) -> int:
        """Number of intervals ``N``."""
        return self.u.shape[0]

    def shifted(self) -> Plan:
        """The plan one step later: drop the first node, repeat the last state and control."""
        return Plan(np.vstack([self.x[1:], self.x[-1:]]), np.vstack([self.u[1:], self.u[-1:]]))


@dataclass(frozen=True)
class SolveStatus:
    """The outcome of one :meth:`MPCSolver.solve` call.

    Attributes:
        success: True when the returned plan is a new solution.
        status: ``"success"``, ``"iteration_limit"``, ``"infeasible"``, ``"non_finite"``
            or ``"solver_failure"``.
        iterations: SQP iterations (``"rti"``/``"sqp"``) or IPOPT iterations.
        solve_time_s: wall time of the whole call in seconds.
        message: the underlying solver's own words.
        inexact_qp: QP steps of this call that the QP solver did not declare converged
            (HPIPM's iteration or step-length limit) but whose KKT residual, checked by us,
            was below ``qp_accept_tol`` and which were therefore taken (as acados' SQP does
            with an iteration-limited QP, except that acados does not check).
        qp_retries: QPs of this call solved a second time with the retry settings
            (``qp_retry``) because the first solve did not converge.
    """

    success: bool
    status: str
    iterations: int
    solve_time_s: float
    message: str
    inexact_qp: int = 0
    qp_retries: int = 0


class MPCSolveError(RuntimeError):
    """Raised by :meth:`MPCSolver.solve` on failure when ``raise_on_failure=True``."""

    def __init__(self, status: SolveStatus):
        super().__init__(f"MPC solve failed ({status.status}): {status.message}. The warm "
                         "start is still a usable fallback plan; build the solver without "
                         "raise_on_failure=True to get it, or check bounds and x0.")
        self.status = status


def _last_line(err: Exception) -> str:
    """CasADi's errors end with the informative line after a stack of call sites."""
    lines = [line for line in str(err).splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__


def _kkt_residual(h, g, a, lba, uba, lbx, ubx, x, lam_a, lam_x, inf: float = np.inf) -> float:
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


class _GaussNewtonSQP:
    """Full-step Gauss–Newton SQP on the transcription; the QP in the step ``Δw``."""

    def __init__(self, ocp: OCP, max_iter: int, tol: float, must_converge: bool,
                 qp_solver: str = "hpipm", qp_options: dict | None = None,
                 hessian_regularisation: float = 0.0, qp_accept_tol: float = 0.0,
                 qp_retry: dict | bool = True):
        if max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {max_iter}")
        if hessian_regularisation < 0:
            raise ValueError(f"hessian_regularisation must be >= 0, got "
                             f"{hessian_regularisation}")
        if qp_solver not in _QP_SILENT or not ca.has_conic(qp_solver):
            raise ValueError(f"qp_solver {qp_solver!r} is not available; choose from "
                             f"{[s for s in _QP_SILENT if ca.has_conic(s)]}")
        if not qp_accept_tol >= 0:
            raise ValueError(f"qp_accept_tol must be >= 0 (0: never accept an unconverged QP "
                             f"step), got {qp_accept_tol}")
        self.max_iter, self.tol, self.must_converge = max_iter, tol, must_converge
        self.accept_tol = qp_accept_tol
        tr = ocp.transcription
        hessian, gradient = ca.hessian(tr.objective, tr.w)
        if hessian_regularisation > 0:
            hessian = hessian + hessian_regularisation * ca.SX.eye(tr.w.shape[0])
        jac = ca.jacobian(tr.constraints, tr.w)
        nx, n_w = ocp.nx, tr.w.shape[0]
        x0 = ca.SX.sym("x0", nx)
        # QP bounds on the step Δw; node 0 is pinned to the measured state.
        lower = ca.vertcat(x0 - tr.w[:nx], ca.DM(tr.w_lower[nx:]) - tr.w[nx:])
        upper = ca.vertcat(x0 - tr.w[:nx], ca.DM(tr.w_upper[nx:]) - tr.w[nx:])
        # The sum of every entry is NaN/inf iff one entry is: a one-number finiteness check
        # that saves converting the sparse matrices to NumPy on every call.
        checksum = (ca.sum1(ca.vec(hessian)) + ca.sum1(gradient) + ca.sum1(ca.vec(jac))
                    + ca.sum1(tr.constraints))
        # QP bounds on A·Δw: the gaps closed (−g), the soft-bound rows within their bounds.
        g_lower = ca.DM(tr.g_lower) - tr.constraints
        g_upper = ca.DM(tr.g_upper) - tr.constraints
        # One SX function of one stacked input z = [w, x0, θ, x_ref] for the whole horizon:
        # converting a NumPy array to CasADi costs ~15 µs per argument, so one argument and
        # bounds computed in CasADi keep the Python overhead per iteration small; SX is
        # evaluated by CasADi's virtual machine (no JIT compiler needed).
        self.linearise = ca.Function(
            "linearise", [ca.vertcat(tr.w, x0, tr.theta, tr.x_ref)],
            [hessian, gradient, jac, g_lower, g_upper, lower, upper, checksum])
        self.n_w = n_w
        options: dict[str, Any] = {"error_on_fail": False, **_QP_SILENT[qp_solver]}
        if qp_solver == "hpipm":
            n = ocp.n_nodes
            # The stage dimensions let HPIPM run its Riccati recursion (w is ordered
            # [x0, v0, x1, v1, …, xN] with v = [u, slacks], the constraints [gap0, con0,
            # gap1, con1, …] with the soft-bound rows as general constraints).
            options.update(N=n, nx=[ocp.nx] * (n + 1), nu=[ocp.nu + ocp.n_soft] * n + [0],
                           ng=list(tr.ng), **_HPIPM_DEFAULTS)
        options.update(qp_options or {})
        self.inf = float(options.get("inf", 1e8)) if qp_solver == "hpipm" else np.inf
        structure = {"h": hessian.sparsity(), "a": jac.sparsity()}
        self.qp = ca.conic("mpc_qp", qp_solver, structure, options)
        # The retry: the same QP again with more careful settings when the first solve did
        # not converge (built once here, used only then).
        if qp_retry is True:
            qp_retry = _HPIPM_RETRY if qp_solver == "hpipm" else {}
        if qp_retry is not False and not isinstance(qp_retry, dict):
            raise TypeError(f"qp_retry must be a dict of QP options, True (the default retry) "
                            f"or False (no retry), got {qp_retry!r}")
        self.retry_qp = None
        if qp_retry:
            retry_options = dict(options)
            for key, value in qp_retry.items():
                merged = {**retry_options[key], **value} if isinstance(value, dict) and \
                    isinstance(retry_options.get(key), dict) else value
                retry_options[key] = merged
            self.retry_qp = ca.conic("mpc_qp_retry", qp_solver, structure, retry_options)

    def _solve_qp(self, qp, data):
        """One QP solve: ``(solution, converged, words)``; CasADi input errors propagate."""
        sol = qp(**data)
        stats = qp.stats()
        if stats["success"]:
            return sol, True, "solved"
        code = stats.get("return_status")
        return sol, False, _HPIPM_STATUS.get(code, str(code)) if isinstance(code, int) else code

    def iterate(self, w, x0, theta, x_ref):
        """Run the SQP from ``w``; returns ``(w, status, iterations, counts, message)``.

        ``counts`` is ``{"inexact": …, "retried": …}``: QP steps taken unconverged under
        ``qp_accept_tol`` and QPs solved again with the retry settings.
        """
        z = np.concatenate([w, x0, theta, x_ref])
        counts = {"inexact": 0, "retried": 0}
        for it in range(1, self.max_iter + 1):
            hessian, gradient, jac, g_lower, g_upper, lower, upper, checksum = \
                self.linearise(z)
            if not np.isfinite(float(checksum)):
                return w, "non_finite", it, counts, (
                    "NaN or inf in the model, cost or derivatives at the current iterate; "
                    "check θ and the warm start")
            data = dict(h=hessian, g=gradient, a=jac, lba=g_lower, uba=g_upper, lbx=lower,
                        ubx=upper)
            try:
                sol, converged, words = self._solve_qp(self.qp, data)
                residual = 0.0 if converged else self._residual(data, sol)
                if not converged and self.retry_qp is not None \
                        and not residual <= self.accept_tol:
                    counts["retried"] += 1
                    retry, converged, retry_words = self._solve_qp(self.retry_qp, data)
                    words = f"{words}; retry: {retry_words}"
                    retry_residual = 0.0 if converged else self._residual(data, retry)
                    if converged or retry_residual < residual:  # the better of the two
                        sol, residual = retry, retry_residual
            except RuntimeError as err:  # CasADi's input checks (e.g. lbx > ubx)
                return w, "solver_failure", it, counts, _last_line(err)
            if not converged:
                if not residual <= self.accept_tol:
                    return w, "solver_failure", it, counts, (
                        f"QP solver failed: {words} (KKT residual {residual:.1e})")
                counts["inexact"] += 1
            step = np.asarray(sol["x"]).ravel()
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

    def _residual(self, data, sol) -> float:
        return _kkt_residual(data["h"], data["g"], data["a"], data["lba"], data["uba"],
                             data["lbx"], data["ubx"], sol["x"], sol["lam_a"], sol["lam_x"],
                             self.inf)


_IPOPT_STATUS = {"Solve_Succeeded": "success", "Solved_To_Acceptable_Level": "success",
                 "Maximum_Iterations_Exceeded": "iteration_limit",
                 "Maximum_CpuTime_Exceeded": "iteration_limit",
                 "Infeasible_Problem_Detected": "infeasible"}


class _Ipopt:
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
            return w, "solver_failure", 0, {}, _last_line(err)
        stats = self.nlp.stats()
        ipopt_status = str(stats.get("return_status", "unknown"))
        status = _IPOPT_STATUS.get(ipopt_status, "solver_failure")
        w_new = np.asarray(sol["x"]).ravel()
        if status == "success" and not np.isfinite(w_new).all():
            status = "non_finite"
        return w_new, status, int(stats.get("iter_count", 0)), {}, f"IPOPT: {ipopt_status}"


_OPTIONS = {"rti": {"max_iter", "qp_solver", "qp_options", "hessian_regularisation",
                    "qp_accept_tol", "qp_retry"},
            "sqp": {"max_iter", "tol", "qp_solver", "qp_options", "hessian_regularisation",
                    "qp_accept_tol", "qp_retry"},
            "ipopt": {"ipopt_options"}}


class MPCSolver:
    """An :class:`OCP` built once into a solver; call :meth:`solve` every control step.

    Attributes:
        ocp: the problem description.
        method: ``"rti"``, ``"sqp"`` or ``"ipopt"``.
        raise_on_failure: raise :class:`MPCSolveError` instead of returning the fallback.
        n_builds: how often the CasADi functions were built (1; ``solve`` never rebuilds).
        n_calls: number of :meth:`solve` calls.
        n_failures: number of failed calls.
        last_plan: the plan returned by the last call (None after :meth:`reset`).
        last_status: the status of the last call.
    """

    def __init__(self, ocp: OCP, method: str = "rti", raise_on_failure: bool = False,
                 **options):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        unknown = set(options) - _OPTIONS[method]
        if unknown:
            raise TypeError(f"unknown option(s) {sorted(unknown)} for method {method!r}; "
                            f"accepted: {sorted(_OPTIONS[method]) + ['raise_on_failure']}")
        self.ocp, self.method, self.raise_on_failure = ocp, method, raise_on_failure
        self._options = options
        self.n_builds = self.n_calls = self.n_failures = 0
        self.last_plan: Plan | None = None
        self.last_status: SolveStatus | None = None
        self._build()

    def _build(self) -> None:
        options = dict(self._options)
        if self.method == "ipopt":
            self._backend = _Ipopt(self.ocp, **options)
        else:
            converge = self.method == "sqp"
            options.setdefault("max_iter", 50 if converge else 1)
            options.setdefault("tol", 1e-8)
            self._backend = _GaussNewtonSQP(self.ocp, must_converge=converge, **options)
        self.n_builds += 1

    def reset(self) -> None:
        """Forget the previous plan (e.g. at the start of an episode)."""
        self.last_plan = None

    # --- conversions ---------------------------------------------------------------------
    def _pack(self, plan: Plan) -> np.ndarray:
        n, nx, nu = self.ocp.n_nodes, self.ocp.nx, self.ocp.nu
        if not isinstance(plan, Plan):
            raise TypeError(f"warm_start must be a Plan or None, got {type(plan).__name__}")
        if plan.x.shape != (n + 1, nx) or plan.u.shape != (n, nu):
            raise ValueError(f"warm_start: expected a Plan with x [{n + 1}, {nx}] and "
                             f"u [{n}, {nu}], got x {plan.x.shape} and u {plan.u.shape}")
        return np.concatenate([np.hstack([plan.x[:-1], plan.u, self._slacks(plan.x[:-1])])
                               .ravel(), plan.x[-1]])

    def _slacks(self, x: np.ndarray) -> np.ndarray:
        """``[N, n_soft]``: the smallest slacks that make the states ``x_0 … x_{N−1}`` feasible."""
        ocp = self.ocp
        soft = list(ocp.soft_states)
        s = np.maximum(0.0, np.maximum(ocp.x_lower[soft] - x[:, soft],
                                       x[:, soft] - ocp.x_upper[soft]))
        s[:ocp.soft_from_node] = 0.0
        return s

    def _unpack(self, w: np.ndarray) -> Plan:
        n, nx, nu = self.ocp.n_nodes, self.ocp.nx, self.ocp.nu
        body = w[:-nx].reshape(n, nx + nu + self.ocp.n_soft)
        return Plan(np.vstack([body[:, :nx], w[None, -nx:]]), body[:, nx:nx + nu])

    def cold_start(self, x0) -> Plan:
        """The guess without history: every state ``x0``, controls 0 clipped to the box."""
        ocp = self.ocp
        u = np.clip(np.zeros(ocp.nu), ocp.u_lower, ocp.u_upper)
        return Plan(np.tile(np.asarray(x0, dtype=float), (ocp.n_nodes + 1, 1)),
                    np.tile(u, (ocp.n_nodes, 1)))

    def _theta_vector(self, theta) -> np.ndarray:
        ocp = self.ocp
        if ocp.stage_parameters:
            return ocp.theta_stages(theta).ravel()
        arr = np.asarray(theta, dtype=float)
        if arr.shape != (ocp.n_params,):
            raise ValueError(f"theta: this OCP has stage_parameters=False and takes one θ of "
                             f"shape ({ocp.n_params},), got {arr.shape}; build the OCP with "
                             "stage_parameters=True for a trajectory [N, P]")
        if not np.isfinite(arr).all():
            raise ValueError("theta contains NaN or inf")
        return arr

    def _x_ref_vector(self, x_ref) -> np.ndarray:
        n, nx = self.ocp.n_nodes, self.ocp.nx
        arr = np.asarray(x_ref, dtype=float)
        if arr.shape == (nx,):
            arr = np.broadcast_to(arr, (n + 1, nx))
        elif arr.shape != (n + 1, nx):
            raise ValueError(f"x_ref: expected shape ({nx},) or ({n + 1}, {nx}), got "
                             f"{arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError("x_ref contains NaN or inf")
        return arr.ravel()

    # --- the control step ----------------------------------------------------------------
    def solve(self, x0, theta, x_ref, warm_start: Plan | None = None) -> tuple[Plan, SolveStatus]:
        """Solve the OCP for the measured state, parameter trajectory and reference.

        Args:
            x0: measured state ``[nx]`` (model units).
            theta: ``[N, P]`` stage-wise parameters θ_0 … θ_{N−1} (θ_k held over interval
                ``k``) or ``[P]`` held over the horizon.
            x_ref: ``[N + 1, nx]`` reference per node or ``[nx]`` for all nodes.
            warm_start: initial guess; None uses the previous plan shifted by one step (the
                real-time warm start), or :meth:`cold_start` on the first call.

        Returns:
            ``(plan, status)``. On failure ``plan`` is the warm start that was used.

        Raises:
            ValueError: inputs of the wrong shape or with NaN/inf.
            MPCSolveError: on failure when built with ``raise_on_failure=True``.
        """
        start = time.perf_counter()
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.ocp.nx,) or not np.isfinite(x0).all():
            raise ValueError(f"x0: expected {self.ocp.nx} finite values "
                             f"{list(self.ocp.model.state_names)}, got {x0!r}")
        theta_vec, x_ref_vec = self._theta_vector(theta), self._x_ref_vector(x_ref)
        if warm_start is None:
            warm_start = (self.last_plan.shifted() if self.last_plan is not None
                          else self.cold_start(x0))
        w, status, iterations, counts, message = self._backend.iterate(
            self._pack(warm_start), x0, theta_vec, x_ref_vec)
        success = status == "success"
        plan = self._unpack(w) if success else warm_start
        self.n_calls += 1
        self.n_failures += not success
        self.last_plan = plan
        self.last_status = SolveStatus(success, status, iterations,
                                       time.perf_counter() - start, message,
                                       counts.get("inexact", 0), counts.get("retried", 0))
        if not success and self.raise_on_failure:
            raise MPCSolveError(self.last_status)
        return plan, self.last_status


def build_solver(ocp: OCP, method: str = "rti", **options) -> MPCSolver:
    """Build the OCP once into a solver that is called every control step.

    Args:
        ocp: the problem description.
        method: ``"rti"`` (real-time iteration, HPIPM), ``"sqp"`` (the same to
            convergence) or ``"ipopt"`` (converged reference).
        **options: ``raise_on_failure`` (all methods); ``max_iter``, ``qp_solver``
            (``"hpipm"``; ``"qrqp"``, ``"osqp"``, ``"daqp"``, ``"piqp"`` for comparison),
            ``qp_options`` (passed to ``casadi.conic``), ``hessian_regularisation`` (added
            to the Gauss–Newton Hessian's diagonal), ``qp_accept_tol`` (take an unconverged
            QP step whose relative KKT residual is at most this; default 0, off),
            ``qp_retry`` (options merged into ``qp_options`` for a second attempt at a QP
            that did not converge; True: HPIPM's ``robust`` mode, :data:`_HPIPM_RETRY`;
            False: none) for ``"rti"``/``"sqp"``; ``tol`` for ``"sqp"``; ``ipopt_options``
            (without the ``ipopt.`` prefix) for ``"ipopt"``.

    Returns:
        An :class:`MPCSolver`.

    Raises:
        ValueError: unknown method or QP solver.
        TypeError: an option the method does not accept.
    """
    return MPCSolver(ocp, method, **options)
