"""Deployment-side inference: a trained predictor as a fast function of its inputs.

For MPC the trained weights are fixed, so they are closed over as compile-time constants:
one jitted call maps ``(history, planned controls)`` to the parameters at the MPC's node
times, with no pytree flattening of the module per call (which costs more than the
network itself for one sample).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.bspline import basis_matrix
from hypermpc.predictors._base import Predictor

__all__ = ["parameter_trajectory_fn"]


def parameter_trajectory_fn(predictor: Predictor, times: np.ndarray, horizon: float
                            ) -> Callable[[jax.Array, jax.Array, jax.Array], jax.Array]:
    """Jitted ``(history_states, history_controls, planned_controls) -> θ(times) [T, P]``.

    Args:
        predictor: a trained predictor (weights are baked into the compiled function).
        times: ``[T]`` times in seconds from the start of the horizon at which θ is needed
            (e.g. the MPC's node times; any step size, any length).
        horizon: t_p, the duration the predictor's control points span (training:
            ``(H - 1)·dt``); beyond it θ returns to θ_const (the paper's extension).

    Returns:
        A function of ``history_states [T_o, nx]``, ``history_controls [T_o, nu]`` and
        ``planned_controls [H, nu]`` (no noise: evaluation mode).
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    if horizon <= 0:
        raise ValueError(f"horizon must be > 0 s, got {horizon}")
    if times.size and times.min() < 0:
        raise ValueError(f"times must be >= 0 s, got min {times.min()}")
    inside = times <= horizon * (1 + 1e-12)
    n = predictor.n_control_points
    basis = np.zeros((times.size, n))
    if inside.any():
        basis[inside] = basis_matrix(n, times[inside] / horizon)
    inside_mask = jnp.asarray(inside)[:, None]

    @jax.jit
    def trajectory(history_states, history_controls, planned_controls):
        control_points, _ = predictor(history_states, history_controls, planned_controls)
        theta = jnp.asarray(basis, control_points.dtype) @ control_points
        return jnp.where(inside_mask, theta, predictor.theta_const[None, :])

    return trajectory
