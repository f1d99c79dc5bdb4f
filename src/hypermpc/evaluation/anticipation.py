"""How well a predicted parameter trajectory follows the ground truth over the horizon.

A simulator can say what a parameter *should* have been at each step of a window (the
drone: the frame force the nominal model needs, from the true rope force and the payload's
motion). These functions score a predictor's θ over the horizon against it, pooled over the
test windows: the coefficient of determination R² (1 − SSE / SST, each component centred
on its own mean over the windows and steps), per horizon step and over the whole horizon,
and the Pearson correlation. R² = 0 is "as good as the mean truth", below 0 is worse.
"""

from __future__ import annotations

import numpy as np

__all__ = ["horizon_fit", "held_constant"]


def held_constant(truth: np.ndarray) -> np.ndarray:
    """``[W, H, C]`` the truth at each window's first step, held over the horizon (what a
    perfect estimate of the present, without anticipation, gives)."""
    return np.broadcast_to(truth[:, :1], truth.shape).copy()


def _r2(residual: np.ndarray, centred: np.ndarray, axes) -> np.ndarray:
    sse = np.sum(residual ** 2, axis=axes)
    sst = np.sum(centred ** 2, axis=axes)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sst > 0, 1.0 - sse / np.where(sst > 0, sst, 1.0), np.nan)


def horizon_fit(predicted: np.ndarray, truth: np.ndarray) -> dict:
    """R², correlation and RMSE of ``predicted`` against ``truth``.

    Args:
        predicted, truth: ``[W, H, C]`` windows × horizon steps × components (e.g. the two
            horizontal forces, pooled). A window with NaN anywhere in ``truth`` is left out.

    Returns:
        ``r2`` (over every window and step), ``r2_by_step`` (``[H]``, across windows at each
        step, each step centred on its own mean), ``corr`` (Pearson, over every window and
        step), ``rmse`` and ``windows`` (how many were scored).

    Raises:
        ValueError: the shapes differ or are not 3-D.
    """
    predicted, truth = np.asarray(predicted, dtype=float), np.asarray(truth, dtype=float)
    if predicted.shape != truth.shape or truth.ndim != 3:
        raise ValueError(f"predicted {predicted.shape} and truth {truth.shape} must both be "
                         "[windows, horizon, components]")
    keep = np.isfinite(truth).all(axis=(1, 2)) & np.isfinite(predicted).all(axis=(1, 2))
    p, t = predicted[keep], truth[keep]
    if not len(t):
        return {"r2": None, "r2_by_step": [], "corr": None, "rmse": None, "windows": 0}
    residual = p - t
    centred = t - t.mean(axis=(0, 1))
    r2 = _r2(residual, centred, axes=None)
    by_step = _r2(residual, t - t.mean(axis=0), axes=(0, 2))
    pc = (p - p.mean(axis=(0, 1))).ravel()
    denominator = np.sqrt(np.sum(pc ** 2) * np.sum(centred ** 2))
    corr = float(np.sum(pc * centred.ravel()) / denominator) if denominator > 0 else None
    return {"r2": None if np.isnan(r2) else float(r2),
            "r2_by_step": [None if np.isnan(v) else float(v) for v in by_step],
            "corr": corr, "rmse": float(np.sqrt(np.mean(residual ** 2))),
            "windows": int(keep.sum())}
