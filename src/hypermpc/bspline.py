"""Clamped uniform B-spline bases (SciPy) for compressing sequences in time.

HyperPM represents both the planned controls and the predicted parameter trajectory by the
control points of a clamped (open) uniform B-spline on the normalised horizon τ ∈ [0, 1]
(degree 4 as in the authors' code, knots with multiplicity d+1 at both ends, so the curve starts on
the first and ends on the last control point). Because the bases are functions of
continuous time, a sequence of any length and sample time can be fitted, and parameter
control points can be evaluated at any set of times, e.g. the MPC's node times.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.interpolate import BSpline

__all__ = [
    "DEFAULT_DEGREE",
    "effective_degree",
    "clamped_knots",
    "basis_matrix",
    "fit_matrix",
    "fit_control_points",
    "evaluate",
    "parameter_trajectory",
]

DEFAULT_DEGREE = 4


def effective_degree(n_control_points: int, degree: int = DEFAULT_DEGREE) -> int:
    """The degree actually used: at most ``n - 1`` (one control point = a constant)."""
    if n_control_points < 1:
        raise ValueError(f"n_control_points must be >= 1, got {n_control_points}")
    if degree < 0:
        raise ValueError(f"degree must be >= 0, got {degree}")
    return min(degree, n_control_points - 1)


def clamped_knots(n_control_points: int, degree: int = DEFAULT_DEGREE) -> np.ndarray:
    """Knot vector on [0, 1] with multiplicity ``degree + 1`` at both ends, uniform inside."""
    k = effective_degree(n_control_points, degree)
    interior = np.linspace(0.0, 1.0, n_control_points - k + 1)[1:-1]
    return np.concatenate([np.zeros(k + 1), interior, np.ones(k + 1)])


@functools.lru_cache(maxsize=256)
def _basis_cached(n: int, degree: int, tau_bytes: bytes) -> np.ndarray:
    tau = np.frombuffer(tau_bytes, dtype=np.float64)
    k = effective_degree(n, degree)
    if n == 1:
        return np.ones((tau.size, 1))
    matrix = BSpline.design_matrix(tau, clamped_knots(n, degree), k).toarray()
    # SciPy's half-open last interval: make the curve end exactly on the last point.
    at_end = tau >= 1.0
    matrix[at_end] = 0.0
    matrix[at_end, -1] = 1.0
    matrix.setflags(write=False)
    return matrix


def basis_matrix(n_control_points: int, tau: np.ndarray, degree: int = DEFAULT_DEGREE
                 ) -> np.ndarray:
    """B-spline basis sampled at normalised times.

    Args:
        n_control_points: number of control points ``n``.
        tau: normalised times in [0, 1], shape ``[T]``.
        degree: spline degree (reduced to ``n - 1`` when ``n`` is small).

    Returns:
        ``[T, n]`` matrix ``N`` with ``curve(tau) = N @ control_points``; rows sum to 1.

    Raises:
        ValueError: if a time lies outside [0, 1].
    """
    tau = np.ascontiguousarray(np.asarray(tau, dtype=np.float64).reshape(-1))
    if tau.size and (tau.min() < -1e-12 or tau.max() > 1.0 + 1e-12):
        raise ValueError(
            f"normalised times must lie in [0, 1], got [{tau.min():.6g}, {tau.max():.6g}]; "
            "use parameter_trajectory() to extend past the horizon"
        )
    return np.array(_basis_cached(n_control_points, degree, np.clip(tau, 0.0, 1.0).tobytes()))


def fit_matrix(n_control_points: int, n_samples: int, degree: int = DEFAULT_DEGREE
               ) -> np.ndarray:
    """Least-squares fit operator ``pinv(N)`` for ``n_samples`` uniform samples on [0, 1].

    Returns:
        ``[n, n_samples]`` matrix ``F`` with ``control_points = F @ samples``.
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    tau = np.linspace(0.0, 1.0, n_samples) if n_samples > 1 else np.zeros(1)
    return np.linalg.pinv(basis_matrix(n_control_points, tau, degree))


def fit_control_points(samples: np.ndarray, n_control_points: int,
                       degree: int = DEFAULT_DEGREE) -> np.ndarray:
    """Least-squares control points of a uniformly sampled sequence spanning the horizon.

    Args:
        samples: ``[T]`` or ``[T, c]`` values at uniform times covering [0, t_p]; any ``T``
            and any sample time (the fit is in normalised time).
        n_control_points: ``n``.
        degree: spline degree.

    Returns:
        ``[n]`` or ``[n, c]`` control points.
    """
    samples = np.asarray(samples, dtype=float)
    return fit_matrix(n_control_points, samples.shape[0], degree) @ samples


def evaluate(control_points: np.ndarray, tau: np.ndarray, degree: int = DEFAULT_DEGREE
             ) -> np.ndarray:
    """Evaluate a spline given by ``control_points [n, ...]`` at normalised times ``tau``."""
    control_points = np.asarray(control_points, dtype=float)
    return np.tensordot(basis_matrix(control_points.shape[0], tau, degree), control_points, 1)


def parameter_trajectory(control_points: np.ndarray, times: np.ndarray, horizon: float,
                         theta_const: np.ndarray, degree: int = DEFAULT_DEGREE) -> np.ndarray:
    """Parameters at arbitrary times, returning to θ_const beyond the trained horizon.

    Args:
        control_points: ``[n, P]`` parameter control points over [0, horizon].
        times: ``[T]`` times in seconds from the start of the horizon (>= 0).
        horizon: t_p, the duration the control points span, in seconds.
        theta_const: ``[P]`` the value used for ``times > horizon`` (the paper's extension:
            Δθ replaced by zero past t + t_p).

    Returns:
        ``[T, P]`` parameter values.
    """
    times = np.asarray(times, dtype=float)
    if horizon <= 0:
        raise ValueError(f"horizon must be > 0 s, got {horizon}")
    if times.size and times.min() < -1e-12:
        raise ValueError(f"times must be >= 0, got min {times.min()}")
    inside = times <= horizon * (1 + 1e-12)
    out = np.broadcast_to(np.asarray(theta_const, dtype=float),
                          (times.size, np.shape(control_points)[1])).copy()
    if inside.any():
        out[inside] = evaluate(control_points, times[inside] / horizon, degree)
    return out
