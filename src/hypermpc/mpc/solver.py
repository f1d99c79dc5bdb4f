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

    HPIPM is called directly (:mod:`hypermpc.mpc._hpipm`, ``qp_interface="direct"``, the
    default where a C compiler is found): the stage blocks go to HPIPM as they are, node 0
    is eliminated, soft bounds are HPIPM's own soft constraints, and the QP is partially
    condensed to ``qp_cond_n`` stages (default ``⌈N/8⌉``) as acados does. Without a C
    compiler, or with options only CasADi's interface has, the same QP goes through
    ``casadi.conic("hpipm")`` (``qp_interface="casadi"``): the same steps (to the QP
    solver's tolerance), but slower: that interface finds the stage blocks in the whole
    horizon's sparse matrices on every call, turns a soft bound into slack controls and
    general rows, and does not condense (:mod:`hypermpc.mpc._hpipm`; measurements in
    ``benchmarks/README.md``).

    Why this solver: of the candidates in the CasADi wheel timed by
    ``python benchmarks/mpc.py --candidates`` (QP solvers behind the same Gauss–Newton step,
    CasADi's ``sqpmethod``, FATROP, IPOPT), HPIPM was the fastest one whose closed loop
    agrees with the converged IPOPT loop, and its Riccati recursion keeps the cost linear in
    ``N``; the figures are in ``docs/decisions.md``.
``"sqp"``
    The same Gauss–Newton SQP with full steps, iterated until the step is below ``tol``
    (default 1e-8, infinity norm); reaching ``max_iter`` (default 50) is a failure.
``"ipopt"``
    IPOPT with the exact Hessian on the same transcription, fully converged: the reference.

The settings are one validated object per method (:mod:`hypermpc.mpc.options`:
``RTIOptions``, ``SQPOptions``, ``IpoptOptions``), given as ``options=`` or as keyword
arguments. Every call returns a :class:`SolveStatus` whose ``status`` is a
:class:`~hypermpc.mpc.status.Status` with ``advice``, and whose ``kkt_residual`` and
``qp_iterations`` are numbers (the message is for people). On failure (QP/NLP solver
failure, NaN/inf in the result, iteration limit of ``"sqp"``/``"ipopt"``) the returned plan
is the warm start (the shifted previous plan by default), so a controller can keep applying
its open-loop continuation, or, with ``raise_on_failure=True``, :class:`MPCSolveError` is
raised. A warm start with NaN/inf is replaced by :meth:`MPCSolver.cold_start`
(``SolveStatus.cold_start``), so a returned plan, and hence the next warm start, is always
finite.
A QP that does not converge is solved once more with careful settings (``qp_retry``, by
default HPIPM's ``robust`` mode with 100 iterations) before the call counts as failed; a
failed QP's message carries the KKT residual of the point the QP solver stopped at.

A per-step budget (``qp_budget``, ``"rti"``/``"sqp"``): at most that many HPIPM iterations
per QP and no retry, so a step's QP time is bounded. A QP stopped by the budget (and not
acceptable under ``qp_accept_tol``) gives its iterate as the plan with the status
``Status.OVER_BUDGET``: the controller applies the best step it has, and the call counts as a
failure in the results (``success`` False).

``qp_accept_tol`` (``"rti"``/``"sqp"``, default 0: off) accepts a QP step that the QP solver
did not declare converged (HPIPM's iteration or step-length limit) when its relative KKT
residual, checked here, is at most this value; such calls count ``SolveStatus.inexact_qp``.
acados' SQP takes an iteration-limited QP step without a check. Off by default because it
needs a well-posed QP: on the pendulum swing-up with a *hard* torque bound the unconverged
steps had the right first control but exploding states late in the horizon, which then
warm-started the next step, and control got worse than with the shifted-plan fallback; with
the soft torque bound (OCP ``soft_states``) the swing-up turns it on
(``docs/decisions.md``, "Unconverged QP steps").
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from hypermpc.errors import ConfigError, HyperMPCError
from hypermpc.mpc._backends import GaussNewtonSQP, Ipopt
from hypermpc.mpc.ocp import OCP
from hypermpc.mpc.options import IpoptOptions, SolverOptions, options_for
from hypermpc.mpc.status import Status

__all__ = ["Plan", "SolveStatus", "Status", "MPCSolveError", "MPCSolver", "build_solver",
           "METHODS"]

METHODS = ("rti", "sqp", "ipopt")
"""Solver methods accepted by :func:`build_solver`."""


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
        status: a :class:`~hypermpc.mpc.status.Status` (``status.advice`` says what it means
            and what to try); ``OVER_BUDGET``: a QP stopped at ``qp_budget`` iterations, the
            plan is its iterate and ``success`` is False.
        iterations: SQP iterations (``"rti"``/``"sqp"``) or IPOPT iterations.
        solve_time_s: wall time of the whole call in seconds.
        message: the underlying solver's own words (for people; code reads the fields).
        inexact_qp: QP steps of this call that the QP solver did not declare converged
            (HPIPM's iteration or step-length limit) but whose KKT residual, checked by us,
            was below ``qp_accept_tol`` and which were therefore taken (as acados' SQP does
            with an iteration-limited QP, except that acados does not check).
        qp_retries: QPs of this call solved a second time with the retry settings
            (``qp_retry``) because the first solve did not converge.
        cold_start: True when the warm start (given, or the shifted previous plan) held NaN
            or inf and :meth:`MPCSolver.cold_start` was used instead.
        qp_iterations: the QP solver's iterations, summed over the call's QPs (0 for IPOPT).
        kkt_residual: the relative KKT residual of the call's last QP step (0 when the QP
            solver converged; NaN for IPOPT and before any QP was solved).
    """

    success: bool
    status: Status
    iterations: int
    solve_time_s: float
    message: str
    inexact_qp: int = 0
    qp_retries: int = 0
    cold_start: bool = False
    qp_iterations: int = 0
    kkt_residual: float = float("nan")


class MPCSolveError(HyperMPCError, RuntimeError):
    """Raised by :meth:`MPCSolver.solve` on failure when ``raise_on_failure=True``."""

    def __init__(self, status: SolveStatus):
        super().__init__(f"MPC solve failed ({status.status}): {status.message}. The warm "
                         "start is still a usable fallback plan; build the solver without "
                         "raise_on_failure=True to get it, or check bounds and x0.")
        self.status = status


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

    def __init__(self, ocp: OCP, method: str | None = None, raise_on_failure: bool = False,
                 options: SolverOptions | None = None, **kwargs):
        if options is None:
            options = options_for("rti" if method is None else method, **kwargs)
        elif kwargs:
            raise ConfigError(f"options given as {type(options).__name__} and as keyword "
                              f"arguments {sorted(kwargs)}: give one of the two")
        elif method is not None and method != options.method:
            raise ConfigError(f"method {method!r} and options for {options.method!r} disagree")
        self.ocp, self.options, self.raise_on_failure = ocp, options, raise_on_failure
        self.method = options.method
        self.n_builds = self.n_calls = self.n_failures = 0
        self.last_plan: Plan | None = None
        self.last_status: SolveStatus | None = None
        self._build()

    @property
    def qp_interface(self) -> str:
        """``"direct"`` (HPIPM called directly), ``"casadi"`` (``casadi.conic``) or
        ``"ipopt"`` (no QP)."""
        return self._backend.interface

    def _build(self) -> None:
        if isinstance(self.options, IpoptOptions):
            self._backend = Ipopt(self.ocp, self.options)
        else:
            self._backend = GaussNewtonSQP(self.ocp, self.options)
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

    def _theta_vector(self, theta, check_range: bool = True) -> np.ndarray:
        ocp = self.ocp
        if ocp.stage_parameters:
            return ocp.theta_stages(theta, check_range=check_range).ravel()
        arr = np.asarray(theta, dtype=float)
        if arr.shape != (ocp.n_params,):
            raise ValueError(f"theta: this OCP has stage_parameters=False and takes one θ of "
                             f"shape ({ocp.n_params},), got {arr.shape}; build the OCP with "
                             "stage_parameters=True for a trajectory [N, P]")
        if not np.isfinite(arr).all():
            raise ValueError("theta contains NaN or inf")
        if check_range:
            ocp.model.check_range(arr)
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
    def solve(self, x0, theta, x_ref, warm_start: Plan | None = None, *,
              check_range: bool = True) -> tuple[Plan, SolveStatus]:
        """Solve the OCP for the measured state, parameter trajectory and reference.

        Args:
            x0: measured state ``[nx]`` (model units).
            theta: ``[N, P]`` stage-wise parameters θ_0 … θ_{N−1} (θ_k held over interval
                ``k``) or ``[P]`` held over the horizon.
            x_ref: ``[N + 1, nx]`` reference per node or ``[nx]`` for all nodes.
            warm_start: initial guess; None uses the previous plan one control period later
                (:meth:`OCP.shift`, the real-time warm start), or :meth:`cold_start` on the
                first call. A guess with NaN/inf is replaced by :meth:`cold_start`
                (``status.cold_start``).
            check_range: reject θ outside the parameters' declared ranges (a negative
                ``positive=True`` parameter: a caller's mistake). :class:`HyperMPC` passes
                False: a predictor's θ is what it learned (HyperDynamics adds an unbounded
                output to θ_base, as the paper defines it), and the closed loop counts the
                steps with such θ instead.

        Returns:
            ``(plan, status)``. On failure ``plan`` is the warm start that was used (over
            the QP budget: the QP's iterate); the plan is always finite.

        Raises:
            ValueError: inputs of the wrong shape or with NaN/inf.
            MPCSolveError: on failure when built with ``raise_on_failure=True``.
        """
        start = time.perf_counter()
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.ocp.nx,) or not np.isfinite(x0).all():
            raise ValueError(f"x0: expected {self.ocp.nx} finite values "
                             f"{list(self.ocp.model.state_names)}, got {x0!r}")
        theta_vec = self._theta_vector(theta, check_range)
        x_ref_vec = self._x_ref_vector(x_ref)
        if warm_start is None:
            warm_start = (self.ocp.shift(self.last_plan) if self.last_plan is not None
                          else self.cold_start(x0))
        w_start = self._pack(warm_start)
        # A NaN/inf guess fails the call, and as the fallback plan it would also be the next
        # warm start, so every later call would fail too: start from scratch instead.
        cold = not np.isfinite(w_start).all()
        if cold:
            warm_start = self.cold_start(x0)
            w_start = self._pack(warm_start)
        result = self._backend.iterate(w_start, x0, theta_vec, x_ref_vec)
        w, status, message = result.w, result.status, result.message
        if status is Status.SUCCESS and not np.isfinite(w).all():
            status, message = Status.NON_FINITE, f"{message}; NaN or inf in the solution"
        if cold:
            message += "; the warm start held NaN or inf, so the cold start was used"
        success = status is Status.SUCCESS
        plan = self._unpack(w) if success or status is Status.OVER_BUDGET else warm_start
        self.n_calls += 1
        self.n_failures += not success
        self.last_plan = plan
        self.last_status = SolveStatus(success, status, result.iterations,
                                       time.perf_counter() - start, message, result.inexact_qp,
                                       result.qp_retries, cold, result.qp_iterations,
                                       result.kkt_residual)
        if not success and self.raise_on_failure:
            raise MPCSolveError(self.last_status)
        return plan, self.last_status


def build_solver(ocp: OCP, method: str | None = None, *, options: SolverOptions | None = None,
                 raise_on_failure: bool = False, **kwargs) -> MPCSolver:
    """Build the OCP once into a solver that is called every control step.

    Args:
        ocp: the problem description.
        method: ``"rti"`` (real-time iteration, HPIPM; the default), ``"sqp"`` (the same to
            convergence) or ``"ipopt"`` (converged reference); implied by ``options``.
        options: the method's settings: :class:`~hypermpc.mpc.options.RTIOptions`,
            :class:`~hypermpc.mpc.options.SQPOptions` or
            :class:`~hypermpc.mpc.options.IpoptOptions` (each field documented there).
        raise_on_failure: raise :class:`MPCSolveError` instead of returning the fallback.
        **kwargs: instead of ``options``, the same fields as keyword arguments
            (``build_solver(ocp, "rti", qp_budget=20)``).

    Returns:
        An :class:`MPCSolver`.

    Raises:
        ConfigError: an unknown method or QP solver, an invalid value (a ``ValueError``).
        OptionTypeError: an option the method does not have (a ``TypeError``).
    """
    return MPCSolver(ocp, method, raise_on_failure, options, **kwargs)
