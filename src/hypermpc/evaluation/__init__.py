"""Long-horizon prediction metrics, figures and markdown reports."""

from hypermpc.evaluation.metrics import PredictionMetrics, prediction_metrics

__all__ = ["PredictionMetrics", "prediction_metrics"]
