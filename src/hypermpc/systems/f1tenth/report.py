"""The F1TENTH report beyond the engine's: the EAC ablation, the σ_robust ablation, the
load-transfer interpretation of HyperPM's l_r, and the prediction figures on the windows of
strongest braking and accelerating."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hypermpc.evaluation.figures import plot_learning_curves
from hypermpc.experiment import (
    BaseComparison,
    Change,
    ParameterFigure,
    PredictionFigures,
    Section,
    comparison_section,
    pick_windows,
)
from hypermpc.experiment.tables import Table, fmt
from hypermpc.models.car import SINGLE_TRACK
from hypermpc.systems.f1tenth import load_transfer as lt

__all__ = ["sections", "select_illustration_windows", "FIGURES"]


def select_illustration_windows(a_x: np.ndarray, episodes: np.ndarray, count: int = 3
                                ) -> list[int]:
    """Per test run the window with the largest spread of the logged a_x over its horizon
    (strong braking and accelerating), at most ``count``; no model's error is looked at."""
    return sorted(pick_windows(-np.std(a_x, axis=1), episodes, count))


def _a_x(ctx):
    """Logged a_x per test run and over every test window's horizon."""
    dt = ctx.dataset.schema.sample_time
    runs = [lt.longitudinal_acceleration(*ep.states.T, dt)
            for ep in ctx.dataset.subset(ctx.split["test"])]
    w = ctx.evaluations.get("hyperpm", next(iter(ctx.evaluations.values())))["windows"]
    windows = np.stack([runs[e][s + np.arange(w.horizon)]
                        for e, s in zip(w.episode, w.start, strict=True)])
    return runs, windows, w


def _label(ctx, w, i: int) -> str:
    ids = ctx.split["test"]
    return f"test run {ids[w.episode[i]]}, samples {w.start[i]}–{w.start[i] + w.horizon - 1}"


FIGURES = PredictionFigures(
    lambda ctx, w: select_illustration_windows(_a_x(ctx)[1], w.episode), margin=0.1,
    label=_label, parameters=(ParameterFigure(
        ("hyperpm",), "hyperpm_l_r.png", lambda ctx, w: _a_x(ctx)[1], "logged a_x [m/s²]",
        title="HyperPM's l_r over the horizon vs the logged longitudinal acceleration",
        options=dict(show=[SINGLE_TRACK.parameter_index("l_r")], hidden_limits=None)),))
"""Every table model's rollout and HyperPM's l_r above the logged a_x."""


def _eac_note(eac: dict) -> list[str]:
    lines = ["", "Deterioration = 100 (E − E_HyperPM) / E, the paper's definition."]
    if "hyperpm_eac" in eac:
        worse = eac["hyperpm_eac"]["error"] > eac["hyperpm"]["error"]
        lines += ["", "Removing the planned controls " + (
            "makes HyperPM worse, as in the paper." if worse else
            "does **not** make HyperPM worse here, unlike the paper.")]
    return lines


def _sigma_section(runs: Mapping[float, str], paper: Mapping[float, tuple[float, float]]
                   ) -> Section:
    """The σ_robust ablation: ``runs`` σ -> run name, ``paper`` σ -> the paper's train and
    validation losses."""

    def compute(ctx) -> dict | None:
        names = {s: n for s, n in runs.items() if n in ctx.evaluations}
        if not names:
            return None
        # the training objective carries the σ noise and the n_reg penalty; the noise-free
        # train-split error separates fitting from regularisation
        train = ctx.evaluate(list(names.values()), "train")
        out = {}
        for s, n in sorted(names.items()):
            h = ctx.histories[n]
            out[f"{s:g}"] = {
                "run": n, "sigma_robust": s, "best_val_error": h.best_val_error,
                "final_train_loss": h.history[-1]["train_loss"] if h.history else None,
                "best_epoch": h.best_epoch, "epochs": len(h.history),
                "train_error_noise_free": float(np.mean(train[n]["errors"])),
                "test_error": float(np.mean(ctx.evaluations[n]["errors"])),
                "paper_train_loss": paper[s][0], "paper_val_loss": paper[s][1]}
        return out

    def figures(ctx, sigma: dict) -> list:
        return [plot_learning_curves(
            ctx.fig_dir / "sigma_ablation.png",
            {f"σ_robust {k} ({r['run']})": ctx.histories[r["run"]].history
             for k, r in sigma.items()}, title="σ_robust ablation: HyperPM learning curves")]

    def render(sigma: dict, results: dict) -> list[str]:
        table = Table(("σ_robust", "run", "epochs", "final train loss", "best val error",
                       "noise-free train error", "test error", "train (paper)",
                       "validation (paper)"),
                      [(k, f"`{r['run']}`", str(r["epochs"]), fmt(r["final_train_loss"]),
                        fmt(r["best_val_error"]), fmt(r["train_error_noise_free"]),
                        fmt(r["test_error"]), str(r["paper_train_loss"]),
                        str(r["paper_val_loss"])) for k, r in sigma.items()])
        best = min(sigma.values(), key=lambda r: r["best_val_error"])
        train = [sigma[k]["train_error_noise_free"] for k in sorted(sigma, key=float)]
        monotone = all(a <= b for a, b in zip(train, train[1:], strict=False))
        return table.markdown() + [
            "", "Only σ_robust differs between the runs (same schedule and seed); the test "
            "error is for information only. Best validation error: σ_robust = "
            f"{best['sigma_robust']:g} (paper: 0.2). " + (
                "As in the paper, the less noise, the lower the noise-free training error."
                if monotone else "Unlike the paper, the noise-free training error does not "
                "fall monotonically as σ_robust shrinks.")]

    return Section("sigma_ablation", "σ_robust ablation (paper: Table \"Prediction loss in "
                   "the F1TENTH task for different σ_robust values\")", compute, render,
                   figures)


def _load(ctx) -> dict | None:
    if "hyperpm" not in ctx.evaluations or "const_l" not in ctx.evaluations:
        return None
    runs, a_x, _ = _a_x(ctx)
    i = SINGLE_TRACK.parameter_index("l_r")
    l_r = float(np.asarray(ctx.evaluations["const_l"]["predictor"].theta_const)[i])
    return {n: lt.analyse(ctx.evaluations[n], runs, a_x, l_r, ctx.preset.stride_test,
                          ctx.preset.spec(n).n_reg)
            for n in ("hyperpm", "hyperpm_eac") if n in ctx.evaluations}


def _load_figure(ctx, load: dict) -> list:
    ids = ctx.split["test"]
    series = load["hyperpm"]["_series"]
    return [lt.load_transfer_figure(ctx.fig_dir / "load_transfer.png", load["hyperpm"],
                                    [f"test run {ids[r['run']]}" for r in series],
                                    ctx.dataset.sample_time)]


def _render_load(load: dict, results: dict) -> list[str]:
    h = load["hyperpm"]
    r, lead = h["pearson"]["freshest"], h["pearson_by_lead"]
    strength = "strong" if abs(r) >= 0.7 else "moderate" if abs(r) >= 0.4 else "weak"
    p = h["l_r_predicted"]
    lines = [
        "HyperPM loads the front axle with F_zf = m g l_r / L; the physical load transfer is "
        "F_zf = (m g l_r,const − m h_cg a_x) / L with a_x = v̇_x − r v_y from the logs "
        f"(Savitzky–Golay, {lt.SAVGOL_WINDOW} samples, order {lt.SAVGOL_ORDER}). l_r,const = "
        f"HyperPM's θ_const {h['l_r_static']:.4f} m (`const_l`: {h['l_r_const_l']:.4f} m); "
        f"HyperPM's l_r on the test windows: mean {p['mean']:.4f} m, std {p['std']:.5f} m, "
        f"range {p['min']:.4f}–{p['max']:.4f} m. Each sample is taken from the latest window "
        "covering it (the freshest forecast, the one an MPC's first stages use).", "",
        f"- h_cg (least squares): **{h['h_cg_m']:.4f} m** — "
        + ("plausible" if h["h_cg_plausible"] else "**not plausible**")
        + f" (we call {lt.CG_HEIGHT_PLAUSIBLE[0]}–{lt.CG_HEIGHT_PLAUSIBLE[1]} m plausible); "
        f"{100 * h['fraction_of_reference_load_transfer']:.1f} % of the load transfer of an "
        f"assumed h_cg = {h['h_cg_reference_m']:.2f} m; {h['n_samples']} samples.",
        f"- Pearson r(HyperPM F_zf, physical F_zf) = **{r:.3f}** ({strength}; averaged over "
        f"all leads {h['pearson']['all_leads']:.3f}; per test run "
        + ", ".join(f"{v:.2f}" for v in h["pearson_per_run"]) + f"); by lead highest at "
        f"k = {int(np.nanargmax(lead))} ({np.nanmax(lead):.2f}).",
        "- Largest parameter variations (std of θ/θ_const): "
        + ", ".join(f"{n} {v:.3f}" for n, v in h["parameter_variation"].items()) + "."]
    val = results["training"].get("hyperpm", {}).get("best_val_error")
    if val:
        lines.append(f"- A physical-size l_r modulation (h_cg = {h['h_cg_reference_m']:.2f} m: "
                     f"mean |Δ_lr| = {100 * h['reference_mean_abs_delta_l_r']:.1f} %) would add "
                     f"n_reg · mean|Δ| = {h['reference_penalty']:.2g} to the training loss, "
                     f"{100 * h['reference_penalty'] / val:.0f} % of HyperPM's validation "
                     "error.")
    if "hyperpm_eac" in load:
        e = load["hyperpm_eac"]
        lines.append(f"- `hyperpm_eac` for comparison: r = {e['pearson']['freshest']:.3f}, "
                     f"h_cg = {e['h_cg_m']:.4f} m.")
    reproduced = r >= 0.4 and h["h_cg_plausible"]
    return lines + ["", f"The paper calls the correlation strong; ours is {strength}. The "
                    "load-transfer interpretation is " + ("reproduced." if reproduced else
                                                           "**not reproduced** in size "
                                                           "(docs/f1tenth.md discusses why).")]


def sections(paper: Mapping[str, float], sigma_runs: Mapping[float, str],
             paper_sigma: Mapping[float, tuple[float, float]]) -> tuple[Section, ...]:
    """The F1TENTH sections; ``paper``: the paper's test errors (its car table),
    ``sigma_runs``: σ_robust -> run name, ``paper_sigma``: σ_robust -> the paper's train and
    validation losses."""
    return (
        comparison_section(BaseComparison(
            "eac_ablation", "EAC ablation (paper: Table \"HyperPM and HyperPM − EAC\", "
            "F1TENTH columns)", "hyperpm", ("model", "error (ours)",
                                            "deterioration vs `hyperpm` [%]", "error (paper)",
                                            "deterioration (paper) [%]"), paper,
            rows=("hyperpm", "hyperpm_eac", "hd_l"), change=Change.DETERIORATION,
            base_row="—", note=_eac_note)),
        _sigma_section(sigma_runs, paper_sigma),
        Section("load_transfer", "Interpretability: load transfer (paper: figure \"Front "
                "tire normal force\")", _load, _render_load, _load_figure))
