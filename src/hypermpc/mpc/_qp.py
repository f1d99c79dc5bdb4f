"""The Gauss–Newton step's QP behind one interface, with two implementations.

:class:`QPSolver` is what the SQP (:class:`~hypermpc.mpc._backends.GaussNewtonSQP`) sees:
evaluate the QP's data at an iterate (:meth:`~QPSolver.linearise`), then solve it with the
first settings or the retry's (:meth:`~QPSolver.solve`), each solve a typed
:class:`QPResult`. The retry, the budget and the acceptance of an unconverged step are
written once, in the SQP, above both:

- :class:`DirectHpipmQP`: HPIPM called directly on the stage blocks
  (:mod:`hypermpc.mpc._hpipm`: native soft bounds, partial condensing);
- :class:`CasadiQP`: ``casadi.conic`` on the whole horizon's sparse QP (any of CasADi's QP
  solvers, every QP option CasADi has).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np

from hypermpc.errors import HyperMPCError
from hypermpc.mpc._hpipm import HpipmOcpQP, library
from hypermpc.mpc._linearise import build_linearisation
from hypermpc.mpc.ocp import OCP
from hypermpc.mpc.options import QP_SILENT, GaussNewtonOptions, QPInterface
from hypermpc.mpc.status import HpipmStatus

__all__ = ["QPResult", "QPSolver", "QPInputError", "DirectHpipmQP", "CasadiQP", "build_qp",
           "kkt_residual", "last_line"]


@dataclass(frozen=True)
class QPResult:
    """One solve of the QP in the step ``Δw``.

    Attributes:
        step: the step (the QP solver's iterate when it did not converge).
        converged: the QP solver declared success and the step is finite.
        code: HPIPM's status (None for another QP solver: see ``words``).
        words: the QP solver's outcome in words.
        residual: the relative KKT residual of ``step`` (0 when converged).
        iterations: the QP solver's iterations.
    """

    step: np.ndarray
    converged: bool
    code: HpipmStatus | None
    words: str
    residual: float
    iterations: int


class QPInputError(HyperMPCError, RuntimeError):
    """The QP solver rejected its input (CasADi's checks, e.g. a lower above an upper
    bound); the SQP reports the call as failed with these words."""


class QPSolver(abc.ABC):
    """The QP of the Gauss–Newton step of one OCP, built once."""

    interface: QPInterface
    """Which implementation this is (``DIRECT`` or ``CASADI``)."""
    has_retry: bool
    """Whether :meth:`solve` has retry settings."""

    @abc.abstractmethod
    def linearise(self, z: np.ndarray) -> bool:
        """Evaluate the QP's data at ``z = [w, x0, θ, x_ref]``; False when not finite."""

    @abc.abstractmethod
    def solve(self, w: np.ndarray, x0: np.ndarray, retry: bool = False) -> QPResult:
        """Solve the QP of the last :meth:`linearise` with the first settings or the retry's.

        Raises:
            QPInputError: the QP solver rejected the data.
        """


class DirectHpipmQP(QPSolver):
    """HPIPM called directly (:class:`~hypermpc.mpc._hpipm.HpipmOcpQP`)."""

    interface = QPInterface.DIRECT

    def __init__(self, qp: HpipmOcpQP, has_retry: bool):
        self.qp, self.has_retry = qp, has_retry

    @property
    def cond_n(self) -> int:
        """The partial-condensing horizon in use (0: none)."""
        return self.qp.cond_n

    def linearise(self, z: np.ndarray) -> bool:
        return self.qp.linearise(z)

    def solve(self, w: np.ndarray, x0: np.ndarray, retry: bool = False) -> QPResult:
        step, code, residual, iterations = self.qp.step(w, x0, 1 if retry else 0)
        status = HpipmStatus.of(code)
        converged = status is HpipmStatus.SUCCESS and bool(np.isfinite(step).all())
        words = status.description if status is not None else str(code)
        return QPResult(step, converged, status, words, 0.0 if converged else residual,
                        iterations)


class Linearisation(NamedTuple):
    """The outputs of the whole horizon's linearisation (``build_linearisation``), named."""

    h: ca.DM
    g: ca.DM
    a: ca.DM
    lba: ca.DM
    uba: ca.DM
    lbx: ca.DM
    ubx: ca.DM
    checksum: ca.DM


class CasadiQP(QPSolver):
    """``casadi.conic`` on the horizon's sparse QP, and a second one with the retry's
    options (built once here, used only when a first solve did not converge)."""

    interface = QPInterface.CASADI

    def __init__(self, ocp: OCP, options: GaussNewtonOptions, qp_options: dict,
                 retry_options: dict | None):
        # the QP's Hessian, gradient, constraint Jacobian and bounds in one function of one
        # stacked input z = [w, x0, θ, x_ref], per-stage blocks as native code when possible
        self.linearisation, h_sparsity, a_sparsity = build_linearisation(
            ocp, options.hessian_regularisation, options.compile)
        structure = {"h": h_sparsity, "a": a_sparsity}
        self.qp = ca.conic("mpc_qp", options.qp_solver, structure, qp_options)
        self.retry_qp = (None if retry_options is None else
                         ca.conic("mpc_qp_retry", options.qp_solver, structure, retry_options))
        self.has_retry = self.retry_qp is not None
        self.inf = float(qp_options.get("inf", 1e8)) if options.qp_solver == "hpipm" else np.inf
        self.hpipm = options.qp_solver == "hpipm"
        self.data: Linearisation | None = None

    def linearise(self, z: np.ndarray) -> bool:
        self.data = Linearisation(*self.linearisation(z))
        return bool(np.isfinite(float(self.data.checksum)))

    def solve(self, w: np.ndarray, x0: np.ndarray, retry: bool = False) -> QPResult:
        d = self.data
        qp = self.retry_qp if retry else self.qp
        try:
            sol = qp(h=d.h, g=d.g, a=d.a, lba=d.lba, uba=d.uba, lbx=d.lbx, ubx=d.ubx)
        except RuntimeError as err:  # CasADi's input checks (e.g. lbx > ubx)
            raise QPInputError(last_line(err)) from err
        stats = qp.stats()
        raw = stats.get("return_status")
        code = HpipmStatus.of(raw) if self.hpipm and isinstance(raw, int) else None
        step = np.asarray(sol["x"]).ravel()
        iterations = int(stats.get("iter_count", 0) or 0)
        if stats["success"]:
            return QPResult(step, True, code, "solved", 0.0, iterations)
        words = code.description if code is not None else str(raw)
        residual = kkt_residual(d.h, d.g, d.a, d.lba, d.uba, d.lbx, d.ubx, sol["x"],
                                sol["lam_a"], sol["lam_x"], self.inf)
        return QPResult(step, False, code, words, residual, iterations)


def build_qp(ocp: OCP, options: GaussNewtonOptions) -> QPSolver:
    """The QP of ``ocp``'s Gauss–Newton step as ``options`` ask for it.

    ``AUTO``: HPIPM directly where that is possible here, else CasADi's interface.

    Raises:
        ConfigError: ``DIRECT`` asked for where it cannot be built (says why).
    """
    from hypermpc.errors import ConfigError

    tr = ocp.transcription
    first = options.qp_settings(ocp.n_nodes, ocp.nx, ocp.nu + ocp.n_soft, tr.ng)
    retry = options.retry_settings(first)
    if options.qp_solver == "hpipm" and options.qp_interface is not QPInterface.CASADI:
        qp, why = _direct(ocp, options, first, retry)
        if qp is not None:
            return qp
        if options.qp_interface is QPInterface.DIRECT:
            raise ConfigError(f"qp_interface='direct': {why}")
    return CasadiQP(ocp, options, first, retry)


def _direct(ocp: OCP, options: GaussNewtonOptions, first: dict, retry: dict | None):
    """``(HPIPM's direct interface, "")`` or ``(None, why it cannot be used)``."""
    lib, why = library()
    if lib is None or not options.compile:
        return None, why or "compile=False (the direct interface is native code)"
    known = {"error_on_fail", "hpipm", "N", "nx", "nu", "ng", "inf", *QP_SILENT["hpipm"]}
    settings = []
    for layer in (first, retry if retry is not None else first):
        hpipm = dict(layer.get("hpipm", {}))
        unknown = (set(layer) - known) | (set(hpipm) - {"mode", "iter_max"})
        if unknown:
            return None, f"options {sorted(unknown)} exist only in CasADi's interface"
        settings.append((str(hpipm.get("mode", "speed")), int(hpipm.get("iter_max", 50))))
    try:
        qp = HpipmOcpQP(ocp, settings, options.cond_n(ocp.n_nodes),
                        options.hessian_regularisation)
    except RuntimeError as err:
        return None, str(err)
    return DirectHpipmQP(qp, retry is not None), ""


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
