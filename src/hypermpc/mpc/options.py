"""The solver settings: one frozen, validated settings object per method.

:func:`~hypermpc.mpc.build_solver` takes either a settings object
(``build_solver(ocp, options=RTIOptions(qp_budget=20))``) or the same fields as keyword
arguments (``build_solver(ocp, "rti", qp_budget=20)``); both are checked here, once, when
the settings are made, so a wrong option fails before anything is built.
"""

from __future__ import annotations

import copy
import enum
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any, ClassVar, Literal

import casadi as ca
import numpy as np

from hypermpc.errors import ConfigError

__all__ = ["QPInterface", "GaussNewtonOptions", "SQPOptions", "RTIOptions", "IpoptOptions",
           "SolverOptions", "options_for", "OptionTypeError", "COND_BLOCK", "auto_cond_n",
           "HPIPM_DEFAULTS", "HPIPM_RETRY", "QP_SILENT"]


class QPInterface(enum.Enum):
    """How the Gauss–Newton SQP hands its QP to HPIPM."""

    AUTO = "auto"
    """HPIPM directly where possible (a C compiler and only options it knows), else CasADi's."""
    DIRECT = "direct"
    """HPIPM directly, or raise when it cannot be built here."""
    CASADI = "casadi"
    """``casadi.conic``: any of CasADi's QP solvers, every QP option CasADi knows."""


HPIPM_DEFAULTS = MappingProxyType({"inf": 1e6, "hpipm": {"mode": "speed", "iter_max": 50}})
"""HPIPM settings for the real-time iteration (measurements: ``docs/decisions.md``).

CasADi passes every variable to HPIPM as a box constraint and replaces ±inf by ``inf``;
with its default 1e8 the huge slacks stall the interior point; 1e6 bounds only the QP
*step*. ``speed`` and ``balance`` check all four KKT residuals (stationarity, equality,
inequality, complementarity) before they report success. ``speed_abs`` (the fastest mode, our
first default) checks only the complementarity: on swing-up QPs it reported success at
points far from stationary (see :func:`~hypermpc.mpc._backends.kkt_residual`), i.e. wrong
steps. ``speed`` solves the same QPs to residuals small enough for the real-time iteration
and stops at its iteration limit less often than ``speed_abs`` on the hardest ones;
``balance`` (iterative refinement) reaches smaller residuals the RTI does not need, at a
higher cost. ``iter_max`` 50 is acados' default.
"""

HPIPM_RETRY = MappingProxyType({"hpipm": {"mode": "robust", "iter_max": 100}})
"""Settings of the second attempt at a QP that did not converge in ``speed`` mode.

On the pendulum swing-up, the QPs that ``speed`` mode left at its iteration limit were solved
by ``robust`` (and ``balance``) mode to the solution IPOPT finds, while more ``speed``
iterations did not help. ``robust`` costs more per iteration than ``speed`` and few steps need
it, so it is the retry, not the default (``docs/decisions.md``, "QP solver settings").
"""

QP_SILENT = MappingProxyType({
    "hpipm": {}, "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False}}, "daqp": {}, "piqp": {}})
"""Per-plugin options that keep the QP solvers quiet (each one spells it differently)."""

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


class OptionTypeError(ConfigError, TypeError):
    """An option the method does not have, or an option of the wrong kind."""


def _is_count(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _merge(base: Mapping, extra: Mapping) -> dict:
    """``base`` updated by ``extra``, nested dicts (a plugin's own options) merged."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = ({**out[key], **value} if isinstance(value, Mapping)
                    and isinstance(out.get(key), Mapping) else value)
    return out


@dataclass(frozen=True)
class GaussNewtonOptions:
    """What the real-time iteration and the SQP share (the Gauss–Newton step and its QP).

    Attributes:
        max_iter: SQP iterations per call (≥ 1).
        qp_solver: CasADi's QP plugin: ``"hpipm"`` (default) or, for comparison, ``"qrqp"``,
            ``"osqp"``, ``"daqp"``, ``"piqp"`` (those in this CasADi build).
        qp_options: options passed to the QP solver (``casadi.conic``'s; merged over
            :data:`HPIPM_DEFAULTS` for HPIPM).
        hessian_regularisation: added to the Gauss–Newton Hessian's diagonal (≥ 0).
        qp_accept_tol: take a QP step the QP solver did not declare converged when its
            relative KKT residual is at most this (0, default: never).
        qp_retry: a second attempt at a QP that did not converge: True (default) with
            :data:`HPIPM_RETRY` (HPIPM) or the same options (other solvers), False for none,
            or a mapping of QP options merged over ``qp_options`` for the retry.
        compile: build the linearisation (and the direct HPIPM interface) as native code.
        qp_budget: at most this many HPIPM iterations per QP and no retry; a QP stopped
            there gives its iterate with the status ``OVER_BUDGET`` (None, default: none).
        qp_interface: a :class:`QPInterface` (or its value as a string).
        qp_cond_n: the direct interface's partial condensing: ``"auto"`` (default,
            ``⌈N/8⌉`` stages from N = 16 on, :data:`COND_BLOCK`), a number of stages ≥ 1,
            or None (no condensing).
        step_length: the fraction of each QP step taken, in (0, 1] (acados'
            ``nlp_solver_step_length`` with a fixed-step globalisation; default 1, the full
            Gauss–Newton step). Below 1 it damps the iterates of a strongly nonlinear
            problem, at the price of slower convergence.
    """

    method: ClassVar[str] = ""
    max_iter: int = 1
    qp_solver: str = "hpipm"
    qp_options: Mapping[str, Any] = field(default_factory=dict)
    hessian_regularisation: float = 0.0
    qp_accept_tol: float = 0.0
    qp_retry: bool | Mapping[str, Any] = True
    compile: bool = True
    qp_budget: int | None = None
    qp_interface: QPInterface = QPInterface.AUTO
    qp_cond_n: int | None | Literal["auto"] = "auto"
    step_length: float = 1.0

    def __post_init__(self) -> None:
        name = type(self).__name__
        if not 0 < self.step_length <= 1:
            raise ConfigError(f"{name}: step_length must be in (0, 1], got "
                              f"{self.step_length!r}")
        if not _is_count(self.max_iter) or self.max_iter < 1:
            raise ConfigError(f"{name}: max_iter must be >= 1, got {self.max_iter!r}")
        if not self.hessian_regularisation >= 0:
            raise ConfigError(f"{name}: hessian_regularisation must be >= 0, got "
                              f"{self.hessian_regularisation}")
        if self.qp_solver not in QP_SILENT or not ca.has_conic(self.qp_solver):
            raise ConfigError(f"qp_solver {self.qp_solver!r} is not available; choose from "
                              f"{[s for s in QP_SILENT if ca.has_conic(s)]}")
        if not isinstance(self.qp_options, Mapping):
            raise ConfigError(f"{name}: qp_options must be a mapping of QP solver options, "
                              f"got {self.qp_options!r}")
        if not self.qp_accept_tol >= 0:
            raise ConfigError(f"qp_accept_tol must be >= 0 (0: never accept an unconverged "
                              f"QP step), got {self.qp_accept_tol}")
        if not (isinstance(self.qp_retry, bool) or isinstance(self.qp_retry, Mapping)):
            raise OptionTypeError(f"qp_retry must be a dict of QP options, True (the default "
                              f"retry) or False (no retry), got {self.qp_retry!r}")
        if self.qp_budget is not None and (not _is_count(self.qp_budget) or self.qp_budget < 1):
            raise ConfigError(f"qp_budget must be a number of QP iterations >= 1 (None: no "
                              f"budget), got {self.qp_budget!r}")
        if self.qp_budget is not None and self.qp_solver != "hpipm":
            raise ConfigError("qp_budget needs qp_solver='hpipm' (its iteration limit)")
        try:
            interface = QPInterface(self.qp_interface)
        except ValueError:
            raise ConfigError(f"qp_interface must be 'auto', 'direct' or 'casadi', got "
                              f"{self.qp_interface!r}") from None
        object.__setattr__(self, "qp_interface", interface)
        if interface is QPInterface.DIRECT and self.qp_solver != "hpipm":
            raise ConfigError("qp_interface='direct' is HPIPM's: it needs qp_solver='hpipm'")
        cond = self.qp_cond_n
        if not (cond is None or (isinstance(cond, str) and cond == "auto")
                or (_is_count(cond) and cond >= 1)):
            raise ConfigError(f"qp_cond_n must be a number of condensed stages >= 1, 'auto' "
                              f"or None (no condensing), got {cond!r}")

    # --- what the settings resolve to ---------------------------------------------------
    def cond_n(self, n_nodes: int) -> int | None:
        """The partial-condensing horizon for an OCP of ``n_nodes`` intervals."""
        return auto_cond_n(n_nodes) if self.qp_cond_n == "auto" else self.qp_cond_n

    def qp_settings(self, n_nodes: int, nx: int, nu: int, ng) -> dict:
        """The first attempt's options for ``casadi.conic`` (and the direct interface)."""
        options: dict[str, Any] = {"error_on_fail": False, **QP_SILENT[self.qp_solver]}
        if self.qp_solver == "hpipm":
            # The stage dimensions let HPIPM run its Riccati recursion (w is ordered
            # [x0, v0, x1, v1, …, xN] with v = [u, slacks], the constraints [gap0, con0,
            # gap1, con1, …] with the soft-bound rows as general constraints).
            options.update(N=n_nodes, nx=[nx] * (n_nodes + 1), nu=[nu] * n_nodes + [0],
                           ng=list(ng), **copy.deepcopy(dict(HPIPM_DEFAULTS)))
        # qp_options replace the defaults key by key (a plugin's dict of options as a whole)
        options.update({k: dict(v) if isinstance(v, Mapping) else v
                        for k, v in self.qp_options.items()})
        if self.qp_budget is not None:  # the budget is the QP's iteration limit
            options["hpipm"] = {**options.get("hpipm", {}), "iter_max": int(self.qp_budget)}
        return options

    def retry_settings(self, first: Mapping) -> dict | None:
        """The retry's options (merged over the first attempt's), or None for no retry."""
        if self.qp_budget is not None or self.qp_retry is False:
            return None
        if self.qp_retry is True:
            extra = HPIPM_RETRY if self.qp_solver == "hpipm" else {}
        else:
            extra = self.qp_retry
        return _merge(first, extra)


@dataclass(frozen=True)
class RTIOptions(GaussNewtonOptions):
    """The real-time iteration (method ``"rti"``, the default): ``max_iter`` (default 1)
    SQP iterations per call from the warm start, which is never a failure for not having
    converged; the other fields as in :class:`GaussNewtonOptions`."""

    method: ClassVar[str] = "rti"


@dataclass(frozen=True)
class SQPOptions(GaussNewtonOptions):
    """The Gauss–Newton SQP iterated to convergence (method ``"sqp"``): the fields of
    :class:`GaussNewtonOptions`, and

    Attributes:
        max_iter: SQP iterations before the call fails with ``ITERATION_LIMIT`` (default 50).
        tol: the step's infinity norm below which the SQP has converged (> 0).
    """

    method: ClassVar[str] = "sqp"
    max_iter: int = 50
    tol: float = 1e-8

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.tol > 0:
            raise ConfigError(f"SQPOptions: tol must be > 0, got {self.tol!r}")


@dataclass(frozen=True)
class IpoptOptions:
    """IPOPT with the exact Hessian, converged (method ``"ipopt"``, the reference).

    Attributes:
        ipopt_options: IPOPT's options without the ``ipopt.`` prefix (e.g.
            ``{"max_iter": 200, "tol": 1e-10}``).
    """

    method: ClassVar[str] = "ipopt"
    ipopt_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.ipopt_options, Mapping):
            raise ConfigError(f"IpoptOptions: ipopt_options must be a mapping of IPOPT "
                              f"options, got {self.ipopt_options!r}")


SolverOptions = RTIOptions | SQPOptions | IpoptOptions
"""The settings of any method."""
_BY_METHOD = {cls.method: cls for cls in (RTIOptions, SQPOptions, IpoptOptions)}


def options_for(method: str, **options) -> SolverOptions:
    """The settings object of ``method`` from keyword arguments (the names of its fields).

    Raises:
        ConfigError: an unknown method, an option the method does not have, or an invalid
            value.
    """
    if method not in _BY_METHOD:
        raise ConfigError(f"method must be one of {tuple(_BY_METHOD)}, got {method!r}")
    cls = _BY_METHOD[method]
    accepted = [f.name for f in fields(cls)]
    unknown = set(options) - set(accepted)
    if unknown:
        raise OptionTypeError(f"unknown option(s) {sorted(unknown)} for method {method!r}; "
                          f"accepted: {sorted(accepted) + ['raise_on_failure']}")
    return cls(**options)
