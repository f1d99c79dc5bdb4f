"""Shooting grids: non-uniform interval lengths and moving a plan along one.

A grid fine near the present and coarse toward the end of the horizon keeps the first
intervals (where the applied control is decided) as accurate as a uniform fine grid while
the far horizon, which only has to steer the plan in the right direction, costs a fraction
of the nodes (:class:`~hypermpc.mpc.ocp.OCP` takes the lengths as ``dt``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["graded_intervals", "shifted_plan", "step_or_intervals"]


def graded_intervals(dt: float, horizon: float, n_nodes: int, n_fine: int) -> np.ndarray:
    """A shooting grid fine near the present and coarse toward the end of the horizon.

    ``n_fine`` intervals of ``dt``, then ``n_nodes − n_fine`` intervals growing geometrically
    from ``dt`` (``h_k = dt·ρ^(k − n_fine + 1)``) so that they sum to ``horizon``.

    Args:
        dt: the fine interval (the control period), s.
        horizon: the total length, s (at least ``n_nodes · dt``).
        n_nodes: number of intervals ``N``.
        n_fine: intervals of length ``dt`` at the start (``1 ≤ n_fine ≤ N``).

    Returns:
        ``[N]`` interval lengths.

    Raises:
        ValueError: sizes out of range, or a horizon the grid cannot reach.
    """
    if not (np.isfinite(dt) and dt > 0) or not np.isfinite(horizon):
        raise ValueError(f"graded_intervals: dt and horizon must be positive and finite, got "
                         f"dt={dt!r}, horizon={horizon!r}")
    if not 1 <= n_fine <= n_nodes:
        raise ValueError(f"graded_intervals: need 1 <= n_fine <= n_nodes, got n_fine={n_fine}, "
                         f"n_nodes={n_nodes}")
    n_coarse, rest = n_nodes - n_fine, horizon - n_fine * dt
    if n_coarse == 0 or np.isclose(rest, n_coarse * dt, rtol=1e-12, atol=0.0):
        if not np.isclose(rest, n_coarse * dt, rtol=1e-9, atol=1e-12):
            raise ValueError(f"graded_intervals: {n_nodes} intervals of {dt} s cover "
                             f"{n_nodes * dt} s, not the horizon {horizon} s")
        return np.full(n_nodes, float(dt))
    if rest < n_coarse * dt:
        raise ValueError(f"graded_intervals: the horizon {horizon} s is shorter than "
                         f"{n_nodes} intervals of {dt} s; use fewer nodes or a uniform grid")
    powers = np.arange(1, n_coarse + 1)
    lo, hi = 1.0, 2.0
    while dt * np.sum(hi ** powers) < rest:
        hi *= 2.0
    for _ in range(200):  # bisection on the growth factor ρ
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dt * np.sum(mid ** powers) < rest else (lo, mid)
    coarse = dt * hi ** powers
    coarse *= rest / coarse.sum()  # exact total
    return np.concatenate([np.full(n_fine, float(dt)), coarse])


def shifted_plan(plan, intervals: np.ndarray):
    """``plan`` one first interval later on the grid of ``intervals`` (``[N]``): the states
    interpolated linearly at ``t_k + h_0``, each interval taking the control the plan applies
    at its start, both held past the end of the horizon (a plan of the same type)."""
    h = np.asarray(intervals, dtype=float)
    t = np.concatenate([[0.0], np.cumsum(h)])
    target = np.minimum(t + h[0], t[-1])
    x = np.stack([np.interp(target, t, plan.x[:, i]) for i in range(plan.x.shape[1])],
                 axis=-1)
    index = np.clip(np.searchsorted(t, target[:-1], side="right") - 1, 0, h.size - 1)
    return type(plan)(x, plan.u[index])


def step_or_intervals(dt, n: int, what: str = "dt"):
    """``dt`` as one step (a float) or ``[n]`` interval lengths.

    ``n`` equal lengths come back as one step, so that times computed from a uniform grid
    are the same to the last bit as from the step itself.

    Raises:
        ValueError: a sequence that is not ``n`` long (names ``what``).
    """
    steps = np.asarray(dt, dtype=float)
    if steps.ndim == 0:
        return float(steps)
    if steps.shape != (n,):
        raise ValueError(f"{what}: expected one step or {n} interval lengths, got shape "
                         f"{steps.shape}")
    return float(steps[0]) if np.all(steps == steps[0]) else steps
