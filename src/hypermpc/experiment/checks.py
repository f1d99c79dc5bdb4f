"""Checks of the paper's claims as data: evaluated on results, rendered, stored.

``Check("hyperpm", "<=", 0.8, "const_l", paper=0.760)`` reads "HyperPM's test error is at
most 0.8 × const_l's (the paper: 0.760)". Every system's checks are evaluated the same way
and stored in ``results.json`` under ``checks``.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

__all__ = ["Check", "evaluate_checks", "render_checks"]

_OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}
_SYMBOL = {"<": "<", "<=": "≤", ">": ">", ">=": "≥"}


@dataclass(frozen=True)
class Check:
    """``subject.metric op value × reference.metric`` (or ``op value`` without reference).

    Attributes:
        subject: the predictor or controller the claim is about.
        op: ``"<"``, ``"<="``, ``">"`` or ``">="``.
        value: the bound (a factor on the reference's metric when ``reference`` is given).
        reference: the predictor or controller compared with, or None for an absolute bound.
        paper: the paper's value of the same quantity (the ratio, for a relative check).
        metric: the results key compared (``error_mean``, ``success_rate``, ...).
        section: the results section (``prediction`` or ``mpc``).
    """

    subject: str
    op: str
    value: float = 1.0
    reference: str | None = None
    paper: float | None = None
    metric: str = "error_mean"
    section: str = "prediction"

    def __post_init__(self) -> None:
        if self.op not in _OPS:
            raise ValueError(f"Check op must be one of {sorted(_OPS)}, got {self.op!r}")

    @property
    def label(self) -> str:
        left = f"`{self.subject}` {self.metric}"
        if self.reference is None:
            return f"{left} {_SYMBOL[self.op]} {self.value:g}"
        factor = "" if self.value == 1 else f"{self.value:g} × "
        return f"{left} {_SYMBOL[self.op]} {factor}`{self.reference}`'s"

    def evaluate(self, results: dict) -> dict:
        """The outcome on a results payload (``met`` is None when a value is missing)."""
        section = results.get(self.section) or {}
        ours = _value(section, self.subject, self.metric)
        ref = None if self.reference is None else _value(section, self.reference, self.metric)
        if self.reference is None:
            compared, ratio = ours, None
        else:
            ratio = None if ours is None or not ref else ours / ref
            compared = ratio
        met = None if compared is None else bool(_OPS[self.op](compared, self.value))
        return {"label": self.label, "subject": self.subject, "op": self.op,
                "value": self.value, "reference": self.reference, "metric": self.metric,
                "section": self.section, "subject_value": ours, "reference_value": ref,
                "ratio": ratio, "paper": self.paper, "met": met}


def _value(section: dict, name: str, metric: str) -> float | None:
    value = section.get(name, {}).get(metric)
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return None
    return float(value)


def evaluate_checks(checks, results: dict) -> list[dict]:
    """Every check's outcome, in order."""
    return [check.evaluate(results) for check in checks]


def render_checks(outcomes: list[dict]) -> list[str]:
    """Markdown bullet lines: what was compared, our value, the paper's, met or not."""
    lines = []
    for c in outcomes:
        if c["met"] is None:
            lines.append(f"- {c['label']}: not evaluated (a value is missing)")
            continue
        if c["reference"] is None:
            ours = f"{c['subject_value']:.4g}"
        else:
            ours = (f"{c['subject_value']:.4g} / {c['reference_value']:.4g} = "
                    f"{c['ratio']:.3f}")
        paper = "" if c["paper"] is None else f"; paper {c['paper']:.4g}"
        verdict = "met" if c["met"] else "**not met**"
        lines.append(f"- {c['label']}: {ours}{paper} — {verdict}")
    return lines
