"""Markdown report and ``results.json`` (schema in the README) for a reproduced experiment."""

from __future__ import annotations

import math
from collections.abc import Mapping

from hypermpc.evaluation.metrics import PredictionMetrics

__all__ = ["prediction_section", "prediction_table"]


def prediction_section(metrics: Mapping[str, PredictionMetrics]) -> dict:
    """The ``prediction`` section of ``results.json``."""
    out = {}
    for name, m in metrics.items():
        out[name] = {"error_mean": m.error_mean, "error_std": m.error_std,
                     "improvement_pct": m.improvement_pct, "n_windows": m.n_windows,
                     "error_median": m.error_median, "error_p90": m.error_p90,
                     "rmse": m.rmse}
    return out


def _as_metrics(row) -> PredictionMetrics:
    if isinstance(row, PredictionMetrics):
        return row
    return PredictionMetrics(**{k: row.get(k) for k in PredictionMetrics.__dataclass_fields__})


def _fmt(value, spec: str = ".3f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return format(value, spec)


def prediction_table(metrics: Mapping[str, PredictionMetrics | Mapping],
                     paper: Mapping[str, Mapping] | None = None, *, reference: str) -> str:
    """Markdown table: our error ± std and improvement beside the paper's numbers.

    Args:
        metrics: row name -> metrics (or their ``results.json`` rows).
        paper: the paper's ``error`` and ``improvement`` by row name.
        reference: the model improvements are measured against (column title).
    """
    metrics = {n: _as_metrics(m) for n, m in metrics.items()}
    rmse_names = list(next(iter(metrics.values())).rmse) if metrics else []
    head = ["model", "windows", "error (ours)", "± std", f"improvement vs {reference} [%]",
            "median", "p90"]
    head += [f"RMSE {n}" for n in rmse_names]
    if paper is not None:
        head += ["error (paper)", "improvement (paper) [%]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, m in metrics.items():
        row = [f"`{name}`", str(m.n_windows), _fmt(m.error_mean, ".4g"),
               _fmt(m.error_std, ".3g"),
               _fmt(m.improvement_pct, ".2f"), _fmt(m.error_median, ".3g"),
               _fmt(m.error_p90, ".3g")]
        row += [_fmt(m.rmse[n], ".3g") for n in rmse_names]
        if paper is not None:
            p = paper.get(name, {})
            row += [_fmt(p.get("error"), ".4g"), _fmt(p.get("improvement"), ".2f")]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
