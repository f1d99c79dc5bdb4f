"""The optimal control problem, described once: model, horizon, costs, bounds, parameters.

An :class:`OCP` is a *description* (the acados/rockit habit): it holds no solver. It is
built into a solver once by :func:`hypermpc.mpc.build_solver`, which is then called many
times with new initial states, parameter trajectories and references.

Transcription (shared by every solver method): direct multiple shooting with ``N =
n_nodes`` intervals of length ``dt`` — one length, or one per interval (a non-uniform
grid, e.g. :func:`~hypermpc.mpc.grid.graded_intervals`: fine near the present, coarse
toward the end of the horizon) — one RK4 step per interval of the *same* model definition
used in training (:meth:`DynamicsModel.f_casadi` through :func:`hypermpc.integrate.rk4_step`),
the control held over the interval (zero-order hold). The controller applies the first interval's
control, so the first interval is the control period; the warm start of the next step is
the plan one first interval later (:meth:`OCP.shift`).

Parameter timing in the MPC: θ_k is held constant over interval ``k`` (the RK4 step ``k``
uses θ_k at its start, midpoint and end). Training samples θ at each step's start, midpoint
and end (:mod:`hypermpc.integrate`); with the MPC step equal to the training step the
difference is the variation of θ within one step, which the B-spline parameter trajectory
keeps small. To feed a HyperPM trajectory, sample it at the interval starts ``t_k`` (or midpoints).

Objective: ``Σ_{k<N} ℓ(x_k, u_k, x_ref_k) + ℓ_N(x_N, x_ref_N)``, with no ``dt`` scaling;
a stage may add least-squares terms ``‖e(x_k, u_k, x_ref_k)‖²`` (``stage_residual``), whose
Gauss–Newton Hessian ``2 JᵀJ`` the real-time solvers take instead of the exact one — for a
non-convex residual such as a sideslip angle (acados' ``NONLINEAR_LS``);
``cost_per_second=True`` weights stage ``k`` by its interval length ``h_k`` (a time
integral ``∫ℓ dt``, which keeps its meaning on a non-uniform grid). Node 0 is fixed to the
measured state ``x0``; the state box applies at nodes ``1 … N`` (as in acados, so that a
measured state slightly outside the box does not make the problem infeasible), the control
box at every interval.

Soft state bounds (``soft_states``): the box of those states becomes ``lb − s_k ≤ x_k ≤ ub
+ s_k`` with a slack ``s_k ≥ 0`` per soft state and node, penalised by ``soft_l1·s_k +
soft_l2·s_k²`` in the objective (acados' ``idxsbx``, ``zl/zu``, ``Zl/Zu``). The L1 term makes
the penalty exact: when a solution within the box exists and ``soft_l1`` exceeds the bound's
multiplier, the slacks are zero and the solution is that of the hard problem; otherwise the
box is violated as little as the weights make worth it, instead of the QP having no (or only
an exploding) solution. The slacks are extra controls of their stage and the softened rows
are general constraints of that stage (``[gap_0, con_0, gap_1, con_1, …]``, the order HPIPM
takes), at nodes ``soft_from_node … N − 1``; the earlier nodes and the terminal node keep the
hard box (CasADi's HPIPM interface has no controls at the last stage to carry its slack).
That is the transcription IPOPT and CasADi's QP interface solve; HPIPM called directly
(:mod:`hypermpc.mpc._hpipm`) takes the same soft boxes as its own soft constraints instead,
with the same penalty and nodes. Plans and warm starts never contain the slacks; the
solvers set them from the states.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from hypermpc.integrate import rk4_step
from hypermpc.models._base import DynamicsModel
from hypermpc.mpc.grid import shifted_plan

__all__ = ["OCP"]

StageCost = Callable[[Any, Any, Any], Any]
"""``stage_cost(x [nx], u [nu], x_ref [nx]) -> scalar`` on CasADi SX columns."""
TerminalCost = Callable[[Any, Any], Any]
"""``terminal_cost(x [nx], x_ref [nx]) -> scalar`` on CasADi SX columns."""


def _bound(value, size: int, default: float, name: str) -> np.ndarray:
    """A read-only float bound vector of ``size`` entries, ``default`` when None."""
    if value is None:
        arr = np.full(size, default)
    else:
        arr = np.array(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(size, float(arr))
        elif arr.shape != (size,):
            raise ValueError(f"OCP.{name}: expected {size} values (or one scalar), got shape "
                             f"{arr.shape}")
        if np.isnan(arr).any():
            raise ValueError(f"OCP.{name} contains NaN; use ±inf for an absent bound")
    arr.setflags(write=False)
    return arr


def _check_scalar_cost(cost, args, name: str) -> None:
    try:
        value = ca.SX(cost(*args))
    except Exception as err:
        raise ValueError(
            f"OCP.{name} must accept CasADi SX columns and return a scalar CasADi expression; "
            f"calling it on symbols failed with {type(err).__name__}: {err}"
        ) from err
    if value.shape != (1, 1):
        raise ValueError(f"OCP.{name} must return a scalar, got shape {value.shape}; "
                         "sum the terms (e.g. with ca.sumsqr or ca.bilin)")


@dataclass(frozen=True, eq=False)
class OCP:
    """A multiple-shooting optimal control problem on a :class:`DynamicsModel`.

    Attributes:
        model: the analytic model ``ẋ = f(x, u, θ)``.
        n_nodes: number of shooting intervals ``N`` (the plan has ``N + 1`` states).
        dt: interval length in seconds, or ``N`` lengths (a non-uniform grid); one RK4
            step per interval. The first interval is the control period.
        stage_cost: ``ℓ(x [nx], u [nu], x_ref [nx]) -> scalar`` CasADi expression. The
            real-time solvers use its Hessian as the Gauss–Newton Hessian, so it should be
            convex in ``(x, u)`` (e.g. quadratic).
        terminal_cost: ``ℓ_N(x [nx], x_ref [nx]) -> scalar`` CasADi expression.
        x_lower, x_upper: state box ``[nx]`` (±inf or None for none), nodes ``1 … N``.
        u_lower, u_upper: control box ``[nu]`` (±inf or None for none), every interval.
        stage_parameters: True: one parameter vector θ_k per interval (HyperMPC, θ given
            as ``[N, P]``); False: one θ ``[P]`` for the whole horizon.
        soft_states: indices of the states whose box is soft (see the module docstring);
            empty: every bound is hard.
        soft_l1, soft_l2: weights of the linear and quadratic slack penalty (``soft_l2 > 0``:
            the QP's Riccati recursion needs a positive definite Hessian in the slacks).
        soft_from_node: first node with a soft box (nodes ``1 … soft_from_node − 1`` keep the
            hard box, e.g. 2 keeps the state the first control reaches within bounds).
        cost_per_second: True: stage ``k``'s cost is ``h_k · ℓ`` (a time integral).
        stage_residual: ``e(x [nx], u [nu], x_ref [nx]) -> [m]`` CasADi column whose squared
            norm is added to every stage's cost, with the Gauss–Newton Hessian ``2 JᵀJ``
            (None: none).
    """

    model: DynamicsModel
    n_nodes: int
    dt: Any
    stage_cost: StageCost = field(repr=False)
    terminal_cost: TerminalCost = field(repr=False)
    x_lower: Any = None
    x_upper: Any = None
    u_lower: Any = None
    u_upper: Any = None
    stage_parameters: bool = True
    soft_states: tuple[int, ...] = ()
    soft_l1: float = 1e3
    soft_l2: float = 1e3
    soft_from_node: int = 1
    cost_per_second: bool = False
    stage_residual: Callable[[Any, Any, Any], Any] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.model, DynamicsModel):
            raise TypeError(f"OCP.model must be a DynamicsModel, got {type(self.model).__name__}")
        if isinstance(self.n_nodes, bool) or not isinstance(self.n_nodes, int | np.integer) \
                or self.n_nodes < 1:
            raise ValueError(f"OCP.n_nodes must be a positive integer (the number of shooting "
                             f"intervals N), got {self.n_nodes!r}")
        self._check_grid()
        nx, nu = self.model.nx, self.model.nu
        for name, size, default in (("x_lower", nx, -np.inf), ("x_upper", nx, np.inf),
                                    ("u_lower", nu, -np.inf), ("u_upper", nu, np.inf)):
            object.__setattr__(self, name, _bound(getattr(self, name), size, default, name))
        for kind, lower, upper, names in (("x", self.x_lower, self.x_upper,
                                           self.model.state_names),
                                          ("u", self.u_lower, self.u_upper,
                                           self.model.control_names)):
            bad = np.flatnonzero(lower > upper)
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"OCP.{kind}_lower[{i}] = {lower[i]} exceeds "
                                 f"OCP.{kind}_upper[{i}] = {upper[i]} ({names[i]!r}); "
                                 "the problem would be infeasible for every initial state")
        if not callable(self.stage_cost) or not callable(self.terminal_cost):
            raise TypeError("OCP.stage_cost and OCP.terminal_cost must be callables on CasADi "
                            "SX columns, e.g. lambda x, u, r: ca.sumsqr(x - r) + ca.sumsqr(u)")
        self._check_soft()
        x, u, r = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("x_ref", nx)
        _check_scalar_cost(self.stage_cost, (x, u, r), "stage_cost")
        _check_scalar_cost(self.terminal_cost, (x, r), "terminal_cost")
        if self.stage_residual is not None:
            try:
                e = ca.SX(self.stage_residual(x, u, r))
            except Exception as err:
                raise ValueError(f"OCP.stage_residual must accept CasADi SX columns and return "
                                 f"a column; calling it failed with {type(err).__name__}: "
                                 f"{err}") from err
            if e.shape[1] != 1:
                raise ValueError(f"OCP.stage_residual must return a column, got shape "
                                 f"{e.shape}")

    def residual_terms(self, x, u, r):
        """``(e, cost)``: the stage's least-squares residual column (empty without
        ``stage_residual``) and its cost ``‖e‖²``."""
        if self.stage_residual is None:
            return ca.SX(0, 1), 0
        e = ca.SX(self.stage_residual(x, u, r))
        return e, ca.sumsqr(e)

    def _check_grid(self) -> None:
        try:
            h = np.array(self.dt, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"OCP.dt must be a step in seconds or {self.n_nodes} interval "
                             f"lengths, got {self.dt!r}") from None
        if h.ndim == 0:
            if not (np.isfinite(h) and h > 0):
                raise ValueError(f"OCP.dt must be a positive finite step in seconds, got "
                                 f"{self.dt!r}")
            object.__setattr__(self, "dt", float(h))
            h = np.full(self.n_nodes, float(h))
        else:
            if h.shape != (self.n_nodes,):
                raise ValueError(f"OCP.dt: expected one step or n_nodes = {self.n_nodes} "
                                 f"interval lengths, got shape {h.shape}")
            if not (np.isfinite(h).all() and (h > 0).all()):
                raise ValueError("OCP.dt: every interval length must be positive and finite")
            h.setflags(write=False)
            object.__setattr__(self, "dt", h)
        h.setflags(write=False)
        object.__setattr__(self, "_intervals", h)

    def _check_soft(self) -> None:
        nx, names = self.model.nx, self.model.state_names
        try:
            soft = tuple(int(i) for i in self.soft_states)
        except (TypeError, ValueError):
            raise ValueError(f"OCP.soft_states must be state indices (0 … {nx - 1} of "
                             f"{list(names)}), got {self.soft_states!r}") from None
        if len(set(soft)) != len(soft) or any(not 0 <= i < nx for i in soft):
            raise ValueError(f"OCP.soft_states must be distinct state indices 0 … {nx - 1} of "
                             f"{list(names)}, got {self.soft_states!r}")
        for i in soft:
            if not (np.isfinite(self.x_lower[i]) or np.isfinite(self.x_upper[i])):
                raise ValueError(f"OCP.soft_states: state {i} ({names[i]!r}) has no bound to "
                                 "soften; give it x_lower/x_upper or drop it from soft_states")
        object.__setattr__(self, "soft_states", soft)
        for name in ("soft_l1", "soft_l2"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"OCP.{name} must be a finite weight >= 0, got {value!r}")
        if soft and not self.soft_l2 > 0:
            raise ValueError("OCP.soft_l2 must be > 0 with soft_states: the Riccati recursion "
                             "of the QP needs a positive definite Hessian in the slacks")
        if isinstance(self.soft_from_node, bool) or not isinstance(self.soft_from_node,
                                                                   int | np.integer) \
                or not 1 <= self.soft_from_node:
            raise ValueError(f"OCP.soft_from_node must be an integer >= 1, got "
                             f"{self.soft_from_node!r}")

    # --- sizes ---------------------------------------------------------------------------
    @property
    def n_soft(self) -> int:
        """Number of soft states (slacks per node)."""
        return len(self.soft_states)

    @property
    def nx(self) -> int:
        return self.model.nx

    @property
    def nu(self) -> int:
        return self.model.nu

    @property
    def n_params(self) -> int:
        return self.model.n_params

    @property
    def n_theta_rows(self) -> int:
        """Rows of θ the problem takes: ``N`` with stage parameters, else 1."""
        return self.n_nodes if self.stage_parameters else 1

    # --- the grid ------------------------------------------------------------------------
    @property
    def intervals(self) -> np.ndarray:
        """``[N]`` interval lengths, s (read-only)."""
        return self._intervals

    @property
    def uniform(self) -> bool:
        """True when every interval has the same length (``dt`` given as one step, or a
        sequence of equal lengths)."""
        h = self._intervals
        return bool(np.all(h == h[0]))

    @property
    def horizon(self) -> float:
        """The horizon's length, s."""
        return float(self._intervals.sum())

    @property
    def node_times(self) -> np.ndarray:
        """``[N + 1]`` times of the nodes from the present, s (``t_0 = 0``)."""
        return np.concatenate([[0.0], np.cumsum(self._intervals)])

    def shift(self, plan):
        """The plan one control period (the first interval) later: the warm start of the next
        step. On a uniform grid the plan moves by one node (the last state and control
        repeated); otherwise the states are interpolated linearly at ``t_k + h_0`` and each
        interval takes the control the plan applies at its start (both held past the end)."""
        if self.uniform:
            return plan.shifted()
        return shifted_plan(plan, self._intervals)

    # --- dynamics ------------------------------------------------------------------------
    @cached_property
    def interval_dynamics(self) -> ca.Function:
        """``F(x [nx], u [nu], θ [P], h) -> x⁺ [nx]``: one RK4 step of ``h``, θ held over it."""
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        th = ca.SX.sym("theta", self.n_params)
        h = ca.SX.sym("h")
        x_next = rk4_step(self.model.f_casadi, x, u, th, th, th, h)
        return ca.Function(f"{self.model.name}_rk4_h", [x, u, th, h], [x_next],
                           ["x", "u", "theta", "h"], ["x_next"])

    @cached_property
    def discrete_dynamics(self) -> ca.Function:
        """``F(x [nx], u [nu], θ [P]) -> x⁺ [nx]``: one RK4 step of the first interval (the
        control period; every interval on a uniform grid), θ held over it."""
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        th = ca.SX.sym("theta", self.n_params)
        x_next = rk4_step(self.model.f_casadi, x, u, th, th, th, float(self._intervals[0]))
        return ca.Function(f"{self.model.name}_rk4", [x, u, th], [x_next],
                           ["x", "u", "theta"], ["x_next"])

    def stage_step(self, k: int, x, u, theta):
        """The state after interval ``k`` from ``x`` (CasADi), the interval's own length."""
        if self.uniform:
            return self.discrete_dynamics(x, u, theta)
        return self.interval_dynamics(x, u, theta, float(self._intervals[k]))

    @cached_property
    def _simulator(self) -> ca.Function:
        # mapaccum: one CasADi call for the whole horizon instead of N Python-level calls.
        if self.uniform:
            return self.discrete_dynamics.mapaccum("simulate", self.n_nodes)
        return self.interval_dynamics.mapaccum("simulate", self.n_nodes)

    def theta_stages(self, theta, where: str = "theta", check_range: bool = True
                     ) -> np.ndarray:
        """Validate θ and return it as ``[N, P]`` (``[P]`` is held over the horizon).

        Args:
            theta: ``[P]`` or ``[N, P]`` parameters (model units).
            where: argument name for error messages.
            check_range: also reject a parameter outside its declared range.

        Raises:
            ValueError: wrong shape, non-finite values, or (``check_range``) a parameter
                declared ``positive=True`` that is negative.
        """
        arr = np.asarray(theta, dtype=float)
        n, p = self.n_nodes, self.n_params
        if arr.shape == (p,):
            arr = np.broadcast_to(arr, (n, p))
        elif arr.shape != (n, p):
            raise ValueError(f"{where}: expected shape ({p},) or ({n}, {p}) (N = {n} intervals,"
                             f" parameters {list(self.model.parameter_names)}), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{where} contains NaN or inf")
        if check_range:
            self.model.check_range(arr, where)
        return arr

    def simulate(self, x0, controls, theta) -> np.ndarray:
        """Shooting trajectory of a fixed control sequence (the OCP's own discretisation).

        Args:
            x0: initial state ``[nx]``.
            controls: ``[N, nu]``, ``controls[k]`` held over interval ``k``.
            theta: ``[P]`` or ``[N, P]``; θ_k is used on interval ``k`` only, so a change
                of θ_k changes the states from node ``k + 1`` on.

        Returns:
            ``[N + 1, nx]`` states, row 0 is ``x0``.
        """
        x0 = np.asarray(x0, dtype=float).reshape(self.nx)
        u = np.asarray(controls, dtype=float).reshape(self.n_nodes, self.nu)
        th = self.theta_stages(theta)
        args = (x0, u.T, th.T) if self.uniform else (x0, u.T, th.T, self._intervals[None])
        traj = np.asarray(self._simulator(*args)).T
        return np.vstack([x0[None], traj])

    # --- transcription -------------------------------------------------------------------
    @cached_property
    def transcription(self):
        """The multiple-shooting NLP in CasADi SX (built once per OCP, shared by solvers;
        :class:`hypermpc.mpc._transcription.Transcription`)."""
        from hypermpc.mpc._transcription import Transcription

        return Transcription.build(self)
