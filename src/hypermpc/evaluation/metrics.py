"""The paper's long-horizon prediction error (the "Error" of Tables 1–3), as the authors' code
computes it: the per-window weighted MSE over the horizon steps and the states."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hypermpc.data import DataError

__all__ = ["PredictionMetrics", "prediction_metrics", "improvement_pct", "paired_win_rate"]


@dataclass(frozen=True)
class PredictionMetrics:
    """Error statistics of one predictor on the test windows.

    Attributes:
        error_mean: mean over windows of the per-window weighted MSE (the table's "Error").
        error_std: standard deviation over windows of the per-window error.
        n_windows: number of test windows.
        rmse: per-state RMSE over all windows and horizon steps, by state name.
        improvement_pct: ``100 (E_ref - E) / E_ref`` against the table's reference model.
        error_median, error_p90: robust statistics of the per-window error (the mean of a
            long-horizon error is dominated by the few windows where a rollout diverges).
    """

    error_mean: float
    error_std: float
    n_windows: int
    rmse: dict[str, float]
    improvement_pct: float | None = None
    error_median: float | None = None
    error_p90: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def improvement_pct(error: float, reference: float) -> float:
    """Improvement in % of ``error`` over ``reference`` (positive = better)."""
    return 100.0 * (reference - error) / reference


def prediction_metrics(window_errors: np.ndarray, predicted: np.ndarray, target: np.ndarray,
                       state_names: tuple[str, ...], reference_error: float | None = None
                       ) -> PredictionMetrics:
    """Summarise per-window errors.

    Args:
        window_errors: ``[N]`` per-window weighted MSE (see ``training.core.window_errors``).
        predicted, target: ``[N, H, nx]`` states.
        state_names: names for the per-state RMSE.
        reference_error: the reference model's mean error, for the improvement.
    """
    window_errors = np.asarray(window_errors, dtype=float)
    if window_errors.size == 0:
        raise DataError("no test windows to evaluate; use more or longer test episodes")
    mean = float(np.mean(window_errors))
    rmse = np.sqrt(np.mean((np.asarray(predicted) - np.asarray(target)) ** 2, axis=(0, 1)))
    return PredictionMetrics(
        error_mean=mean,
        error_std=float(np.std(window_errors)),
        n_windows=int(window_errors.size),
        rmse={n: float(v) for n, v in zip(state_names, rmse, strict=True)},
        improvement_pct=None if reference_error is None else improvement_pct(mean,
                                                                             reference_error),
        error_median=float(np.median(window_errors)),
        error_p90=float(np.percentile(window_errors, 90)),
    )


def paired_win_rate(errors_a: np.ndarray, errors_b: np.ndarray) -> float:
    """Fraction of windows where model A's error is below model B's (same windows)."""
    errors_a, errors_b = np.asarray(errors_a), np.asarray(errors_b)
    if errors_a.shape != errors_b.shape:
        raise ValueError(f"paired comparison needs the same windows, got {errors_a.shape} "
                         f"and {errors_b.shape}")
    return float(np.mean(errors_a < errors_b))
