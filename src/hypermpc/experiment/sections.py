"""Report sections every system may declare: test errors against a base predictor's, and
closed-loop cost relative to a reference controller's.

A system declares what is compared (:class:`BaseComparison`, :class:`RelativeCost`); the
section builders here compute the rows from the results, store them in ``results.json``
and render the table, the same way for every system.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from hypermpc.experiment.system import Section
from hypermpc.experiment.tables import Table, code, fmt

__all__ = ["Change", "improvement_pct", "deterioration_pct", "BaseComparison",
           "comparison_section", "RelativeCost", "relative_cost_section"]


def improvement_pct(error: float, base: float) -> float:
    """``100 (E_base − E) / E_base``: the paper's improvement over a base model."""
    return 100 * (base - error) / base


def deterioration_pct(error: float, base: float) -> float:
    """``100 (E − E_base) / E``: the paper's EAC table divides by the model's own error, e.g.
    (0.0147 − 0.0123) / 0.0147 = 16.32 %."""
    return 100.0 * (error - base) / error


class Change(enum.Enum):
    """How a predictor's test error is compared with its base's, in percent."""

    IMPROVEMENT = "improvement"
    DETERIORATION = "deterioration"

    def percent(self, error: float, base: float) -> float:
        if self is Change.IMPROVEMENT:
            return improvement_pct(error, base)
        return deterioration_pct(error, base)

    @property
    def key(self) -> str:
        """The row field of ours (``paper_`` + it: the paper's)."""
        return f"{self.value}_pct"


@dataclass(frozen=True)
class BaseComparison:
    """Each predictor's test error against its base predictor's, ours beside the paper's.

    Attributes:
        key, title: the section's ``results.json`` key and report heading.
        base: predictor -> its base, in row order (each row records its base); or one base
            for every predictor of ``rows``.
        rows: the predictors compared with a single ``base``, in row order.
        paper: predictor -> the paper's test error (absent: no paper number).
        columns: the table's titles: predictor, error, change, paper error, paper change
            (preceded by the base's column with ``base_labels``).
        change: how the errors are compared.
        base_labels: base -> the text of a first column naming it (e.g. the base model of a
            family of predictors); None: no such column.
        base_row: the text of the change columns in a base's own row (None: the value, 0).
        note: ``rows -> markdown lines`` under the table (a definition, a verdict).
    """

    key: str
    title: str
    base: str | Mapping[str, str]
    columns: tuple[str, ...]
    paper: Mapping[str, float] = field(default_factory=dict)
    rows: tuple[str, ...] = ()
    change: Change = Change.IMPROVEMENT
    base_labels: Mapping[str, str] | None = None
    base_row: str | None = None
    note: Callable[[dict], list[str]] = lambda rows: []

    def bases(self) -> dict[str, str]:
        """Predictor -> base, in row order."""
        if isinstance(self.base, str):
            return {n: self.base for n in self.rows}
        return dict(self.base)


def comparison_section(decl: BaseComparison) -> Section:
    """The :class:`~hypermpc.experiment.system.Section` of ``decl``."""
    change = decl.change

    def compute(ctx) -> dict | None:
        pred, paper = ctx.payload["prediction"], decl.paper
        out = {}
        for name, base in decl.bases().items():
            if name not in pred or base not in pred:
                continue
            error = pred[name]["error_mean"]
            theirs = paper.get(name)
            row = {} if isinstance(decl.base, str) else {"base": base}
            out[name] = {**row, "error": error,
                         change.key: change.percent(error, pred[base]["error_mean"]),
                         "paper_error": theirs, f"paper_{change.key}": (
                             None if theirs is None or base not in paper
                             else change.percent(theirs, paper[base]))}
        return out or None

    def render(rows: dict, results: dict) -> list[str]:
        cells = []
        for name, r in rows.items():
            base = r.get("base", decl.base)
            own = decl.base_row is not None and name == base
            first = () if decl.base_labels is None else (decl.base_labels[base],)
            cells.append((*first, code(name), f"{r['error']:.4g}",
                          decl.base_row if own else f"{r[change.key]:.2f}",
                          fmt(r["paper_error"]),
                          decl.base_row if own else fmt(r[f"paper_{change.key}"], ".2f")))
        return Table(decl.columns, cells).markdown() + decl.note(rows)

    return Section(decl.key, decl.title, compute, render)


@dataclass(frozen=True)
class RelativeCost:
    """Each controller's mean closed-loop cost over a reference controller's, with other
    numbers of the task's summaries beside it.

    Attributes:
        key, title: the section's ``results.json`` key and report heading.
        reference: the controller whose cost is 1.
        metrics: ``(summary field, column title)`` shown beside the ratio (``.3f``).
        task: the closed-loop task (None: the system's first).
        note: markdown lines under the table.
    """

    key: str
    title: str
    reference: str
    metrics: tuple[tuple[str, str], ...] = ()
    task: str | None = None
    note: tuple[str, ...] = ()

    @property
    def ratio_key(self) -> str:
        return f"cost_relative_to_{self.reference}"


def relative_cost_section(decl: RelativeCost) -> Section:
    """The :class:`~hypermpc.experiment.system.Section` of ``decl``."""

    def compute(ctx) -> dict | None:
        task = ctx.system.task(decl.task)
        mpc = ctx.payload.get(ctx.system.results_key(task.name))
        if not mpc or decl.reference not in mpc:
            return None
        ref = mpc[decl.reference]["cost_mean"]
        return {n: {decl.ratio_key: m["cost_mean"] / ref, **{k: m.get(k) for k, _ in decl.metrics}}
                for n, m in mpc.items()}

    def render(rows: dict, results: dict) -> list[str]:
        columns = ("controller", f"cost / {code(decl.reference)}'s",
                   *(title for _, title in decl.metrics))
        cells = [(code(n), f"{r[decl.ratio_key]:.3f}", *(fmt(r[k], ".3f") for k, _ in decl.metrics))
                 for n, r in rows.items()]
        lines = Table(columns, cells).markdown()
        return lines + ["", *decl.note] if decl.note else lines

    return Section(decl.key, decl.title, compute, render)
