"""The anticipation section: each predictor's parameter trajectory against the simulator's
ground truth over the horizon (``results.json`` → ``anticipation``).

A system whose simulator knows the hidden cause declares what the parameters should have
been (:class:`Anticipation`); the engine scores every predictor's θ over the test windows'
horizons with :func:`~hypermpc.evaluation.anticipation.horizon_fit`, beside ``truth_held``
(the truth at each window's first step held over the horizon: a perfect estimate of the
present that anticipates nothing).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hypermpc.data import Windows
from hypermpc.evaluation.anticipation import held_constant, horizon_fit
from hypermpc.experiment.system import Section
from hypermpc.experiment.tables import Table, code, fmt

__all__ = ["Anticipation", "TRUTH_HELD", "anticipation_section"]

TRUTH_HELD = "truth_held"
"""The row of the truth at each window's start held constant."""


@dataclass(frozen=True)
class Anticipation:
    """What the parameters should have been, and which of them are scored together.

    Attributes:
        truth: ``(windows, sample_time) -> [W, H, P]`` the true parameters at the windows'
            horizon samples (NaN for a parameter without a truth).
        groups: ``(name, parameter names)`` scored together, e.g.
            ``("horizontal", ("fx", "fy"))``; each gives ``r2_<name>``, ``corr_<name>``,
            ``rmse_<name>`` and ``r2_<name>_by_step`` per predictor.
        predictors: the predictors scored (default: every evaluated one); a predictor whose
            parameters mean something else (e.g. forces on top of a network's) is left out.
        note: a sentence under the table (what the truth is).
        model_truth: ``(windows, sample_time, θ_const) -> [W, H, P]`` what the predictor's own
            model, with its θ_const, needs on the measured trajectory (e.g. the force that
            makes its acceleration the measured one). The simulator's truth names the
            physical cause but not the model's other mismatches (a fitted drag, a thrust
            coefficient), which the predicted parameters also correct; each group is scored
            against it too, as ``<group>_model``.
    """

    truth: Callable[[Windows, float], np.ndarray]
    groups: tuple[tuple[str, tuple[str, ...]], ...]
    predictors: tuple[str, ...] | None = None
    note: str = ""
    model_truth: Callable[[Windows, float, np.ndarray], np.ndarray] | None = None


def _theta_at_samples(theta_half: np.ndarray, horizon: int) -> np.ndarray:
    """``[W, H, P]`` θ at the horizon's state samples (``theta_half[:, 2k]``; one row held)."""
    if theta_half.shape[1] == 1:
        return np.repeat(theta_half, horizon, axis=1)
    return theta_half[:, ::2][:, :horizon]


def _scores(theta: np.ndarray, truth: np.ndarray, groups, model, suffix: str = "") -> dict:
    row = {}
    for group, names in groups:
        group = group + suffix
        idx = [model.parameter_index(n) for n in names]
        fit = horizon_fit(theta[..., idx], truth[..., idx])
        row.update({f"r2_{group}": fit["r2"], f"corr_{group}": fit["corr"],
                    f"rmse_{group}": fit["rmse"], f"r2_{group}_by_step": fit["r2_by_step"]})
        row["windows"] = fit["windows"]
    return row


def anticipation_section(decl: Anticipation) -> Section:
    """The :class:`~hypermpc.experiment.system.Section` of ``decl``."""

    def compute(ctx) -> dict | None:
        dt = ctx.dataset.schema.sample_time
        model = ctx.system.model
        rows, held = {}, None
        for name, result in ctx.evaluations.items():
            if decl.predictors is not None and name not in decl.predictors:
                continue
            windows = result["windows"]
            truth = np.asarray(decl.truth(windows, dt), dtype=float)
            theta = _theta_at_samples(np.asarray(result["theta_half"]), windows.states.shape[1])
            if theta.shape[-1] != model.n_params:
                continue
            rows[name] = _scores(theta, truth, decl.groups, model)
            if held is None:
                held = _scores(held_constant(truth), truth, decl.groups, model)
            if decl.model_truth is not None:
                own = np.asarray(decl.model_truth(windows, dt, np.asarray(
                    result["predictor"].theta_const, dtype=float)), dtype=float)
                rows[name] |= _scores(theta, own, decl.groups, model, "_model")
                if f"r2_{decl.groups[0][0]}_model" not in held:
                    held |= _scores(held_constant(own), own, decl.groups, model, "_model")
        if not rows:
            return None
        return {**rows, TRUTH_HELD: held}

    def render(rows: dict, results: dict) -> list[str]:
        groups = [g for g, _ in decl.groups]
        own = [g for g in groups if any(f"r2_{g}_model" in r for r in rows.values())]
        head = ["predictor"] + [c for g in groups for c in
                                (f"R² {g}", f"corr {g}", f"R² {g} (first / last step)")] + [
            c for g in own for c in (f"R² {g}, the model's need", f"corr {g}, the model's need")]
        table = []
        for name, r in rows.items():
            cells = [code(name) if name != TRUTH_HELD else "truth at the start, held"]
            for g in groups:
                steps = r.get(f"r2_{g}_by_step") or [None]
                cells += [fmt(r.get(f"r2_{g}"), ".3f"), fmt(r.get(f"corr_{g}"), ".3f"),
                          f"{fmt(steps[0], '.3f')} / {fmt(steps[-1], '.3f')}"]
            cells += [fmt(r.get(f"{k}_{g}_model"), ".3f") for g in own for k in ("r2", "corr")]
            table.append(cells)
        windows = next(iter(rows.values())).get("windows")
        return Table(head, table).markdown() + [
            "", f"{windows} test windows; R² over every window and horizon step (1 is the "
            "truth, 0 its mean). " + decl.note + (
                " \"The model's need\": what each predictor's own model, with its θ_const, "
                "needs on the measured trajectory." if own else "")]

    return Section("anticipation", "Anticipation: the predicted parameters against the "
                   "simulator's truth over the horizon", compute, render)
