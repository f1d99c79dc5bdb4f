"""The F1TENTH car on the real logs (the paper's car tables): the system declaration.

Paper settings (appendix D.3 and Tables 15–18; the authors' code where they are silent, e.g.
the state weights): history 50, horizon 85
samples at 100 Hz, stride 5, state weights [v_x, v_y, r] = 1; HyperPM 8 control points,
GRU 16, 32 features, σ_robust 0.5, n_reg 0.2, Δ_max 0.5; HD GRU 16 + 2×128; res 1×64.
Besides the paper's seven predictors every preset trains the σ_robust ablation (HyperPM
with σ_robust 0.05 and 0.2, named ``hyperpm_sigma0.05`` and ``hyperpm_sigma0.2``). The
quick preset and every difference from the paper are explained in ``docs/f1tenth.md``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hypermpc.evaluation.figures import plot_learning_curves
from hypermpc.experiment import Check, DataSource, Preset, Section, System
from hypermpc.experiment.figures import parameter_figure, pick_windows, rollout_figure
from hypermpc.experiment.report import fmt
from hypermpc.models.car import SINGLE_TRACK
from hypermpc.predictors import HyperDynamicsConfig, HyperPMConfig, PredictorSpec, ResidualConfig
from hypermpc.systems.f1tenth import load_transfer as lt
from hypermpc.systems.f1tenth.data import (
    F1TENTH_HISTORY,
    F1TENTH_HORIZON,
    F1TENTH_SPLIT,
    F1TENTH_STRIDE,
    find_default_csv,
    load_f1tenth,
)
from hypermpc.training import TrainConfig

__all__ = ["F1TENTH_SYSTEM", "PAPER_CAR_TABLE", "SIGMA_ABLATION", "deterioration_pct",
           "select_illustration_windows"]

PAPER_CAR_TABLE = {
    "const_s": (0.0240, 0.0), "const_l": (0.0177, 26.25), "hd_s": (0.0501, -108.75),
    "hd_l": (0.0137, 42.92), "res": (0.0091, 62.08), "hyperpm": (0.0123, 48.75),
    "hyperpm_eac": (0.0147, 38.75)}
"""The paper's car prediction table (and the EAC ablation): error, improvement vs const_s."""
PAPER_SIGMA_TABLE = {0.5: (0.0084228, 0.01168), 0.2: (0.0070832, 0.010384),
                     0.05: (0.0062105, 0.010678)}
"""The paper's σ_robust table: prediction loss on the train and validation sets."""

_HYPERPM = HyperPMConfig(n_control_points=8, gru_size=16, features=32, hidden2=64,
                         delta_max=0.5, sigma_robust=0.5, band=2, last_point_on_const=False)
SIGMA_ABLATION = {s: "hyperpm" if s == _HYPERPM.sigma_robust else f"hyperpm_sigma{s:g}"
                  for s in (0.05, 0.2, 0.5)}
"""σ_robust -> run name (0.5, the paper's choice, is ``hyperpm``). The name only labels the
run: :func:`hypermpc.predictors.build_predictor` builds the architecture."""

_HYPERPM_SPEC = PredictorSpec("hyperpm", "long", 128, n_reg=0.2, architecture=_HYPERPM)
# Training order: const_l first (the others start from it), the HyperPM-sized runs early.
_PREDICTORS = (
    PredictorSpec("const_l", "long", 128, init_from=None),
    PredictorSpec("const_s", "single", 256, init_from=None),
    _HYPERPM_SPEC,
    *(replace(_HYPERPM_SPEC, name=n, architecture=replace(_HYPERPM, sigma_robust=s))
      for s, n in SIGMA_ABLATION.items() if n != "hyperpm"),
    PredictorSpec("hd_l", "long", 256, architecture=HyperDynamicsConfig(16, 128)),
    PredictorSpec("hyperpm_eac", "long", 128, n_reg=0.2,
                  architecture=replace(_HYPERPM, use_planned_controls=False)),
    PredictorSpec("res", "long", 128, architecture=ResidualConfig((64,), (0, 1, 2))),
    PredictorSpec("hd_s", "single", 256, architecture=HyperDynamicsConfig(16, 128)),
)
_WINDOWS = dict(history=F1TENTH_HISTORY, horizon=F1TENTH_HORIZON, stride_train=F1TENTH_STRIDE,
                stride_val=F1TENTH_STRIDE, stride_test=F1TENTH_STRIDE, n_episodes=0)
PAPER = Preset("paper", train=TrainConfig(epochs=2000), predictors=_PREDICTORS, **_WINDOWS)
QUICK = Preset("quick", train=TrainConfig(epochs=120, lr=5e-3, lr_schedule="cosine"),
               predictors=_PREDICTORS,
               steps={"const_l": (60, None), "const_s": (60, None), "hd_s": (60, None)},
               **_WINDOWS)
"""The paper's architectures and windows; 120 epochs (60 for the cheap models), cosine decay."""
TINY = Preset("tiny", train=TrainConfig(epochs=2, steps_per_epoch=3, lr=2e-3),
              predictors=tuple(replace(s, batch_size=16) for s in _PREDICTORS), **_WINDOWS)
"""For tests: a handful of steps."""


def deterioration_pct(error: float, reference: float) -> float:
    """The EAC table's deterioration against HyperPM, ``100 (E − E_ref) / E`` (the paper
    divides by the model's own error: (0.0147 − 0.0123) / 0.0147 = 16.32 %)."""
    return 100.0 * (error - reference) / error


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


def _figures(ctx) -> list:
    _, a_x, w = _a_x(ctx)
    chosen = select_illustration_windows(a_x, w.episode)
    ids = ctx.split["test"]
    labels = [f"test run {ids[w.episode[i]]}, samples {w.start[i]}–{w.start[i] + w.horizon - 1}"
              for i in chosen]
    paths = [rollout_figure(ctx, chosen, labels, margin=0.1)]
    if "hyperpm" in ctx.evaluations:
        paths.append(parameter_figure(
            ctx, "hyperpm", "hyperpm_l_r.png", chosen, labels, a_x[chosen],
            "logged a_x [m/s²]", show=[SINGLE_TRACK.parameter_index("l_r")],
            hidden_limits=None,
            title="HyperPM's l_r over the horizon vs the logged longitudinal acceleration"))
    return paths


def _eac(ctx) -> dict | None:
    pred = ctx.payload["prediction"]
    if "hyperpm" not in pred:
        return None
    ours, paper = pred["hyperpm"]["error_mean"], PAPER_CAR_TABLE["hyperpm"][0]
    return {n: {"error": pred[n]["error_mean"],
                "deterioration_pct": deterioration_pct(pred[n]["error_mean"], ours),
                "paper_error": PAPER_CAR_TABLE[n][0],
                "paper_deterioration_pct": deterioration_pct(PAPER_CAR_TABLE[n][0], paper)}
            for n in ("hyperpm", "hyperpm_eac", "hd_l") if n in pred}


def _render_eac(eac: dict, results: dict) -> list[str]:
    lines = ["| model | error (ours) | deterioration vs `hyperpm` [%] | error (paper) | "
             "deterioration (paper) [%] |", "|---|---|---|---|---|"]
    for n, r in eac.items():
        d = ("—", "—") if n == "hyperpm" else (f"{r['deterioration_pct']:.2f}",
                                               f"{r['paper_deterioration_pct']:.2f}")
        lines.append(f"| `{n}` | {r['error']:.4g} | {d[0]} | {r['paper_error']} | {d[1]} |")
    lines += ["", "Deterioration = 100 (E − E_HyperPM) / E, the paper's definition."]
    if "hyperpm_eac" in eac:
        worse = eac["hyperpm_eac"]["error"] > eac["hyperpm"]["error"]
        lines += ["", "Removing the planned controls " + (
            "makes HyperPM worse, as in the paper." if worse else
            "does **not** make HyperPM worse here, unlike the paper.")]
    return lines


def _sigma(ctx) -> dict | None:
    names = {s: n for s, n in SIGMA_ABLATION.items() if n in ctx.evaluations}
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
            "paper_train_loss": PAPER_SIGMA_TABLE[s][0], "paper_val_loss": PAPER_SIGMA_TABLE[s][1]}
    return out


def _sigma_figure(ctx, sigma: dict) -> list:
    return [plot_learning_curves(
        ctx.fig_dir / "sigma_ablation.png",
        {f"σ_robust {k} ({r['run']})": ctx.histories[r["run"]].history for k, r in sigma.items()},
        title="σ_robust ablation: HyperPM learning curves")]


def _render_sigma(sigma: dict, results: dict) -> list[str]:
    lines = ["| σ_robust | run | epochs | final train loss | best val error | noise-free train "
             "error | test error | train (paper) | validation (paper) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for k, r in sigma.items():
        lines.append(f"| {k} | `{r['run']}` | {r['epochs']} | {fmt(r['final_train_loss'])} | "
                     f"{fmt(r['best_val_error'])} | {fmt(r['train_error_noise_free'])} | "
                     f"{fmt(r['test_error'])} | {r['paper_train_loss']} | "
                     f"{r['paper_val_loss']} |")
    best = min(sigma.values(), key=lambda r: r["best_val_error"])
    train = [sigma[k]["train_error_noise_free"] for k in sorted(sigma, key=float)]
    monotone = all(a <= b for a, b in zip(train, train[1:], strict=False))
    return lines + ["", "Only σ_robust differs between the runs (same schedule and seed); the "
                    "test error is for information only. Best validation error: σ_robust = "
                    f"{best['sigma_robust']:g} (paper: 0.2). " + (
                        "As in the paper, the less noise, the lower the noise-free training "
                        "error." if monotone else "Unlike the paper, the noise-free training "
                        "error does not fall monotonically as σ_robust shrinks.")]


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


F1TENTH_SYSTEM = System(
    name="f1tenth", title="F1TENTH — long-horizon prediction on the real logs",
    model=SINGLE_TRACK, state_weights=(1.0, 1.0, 1.0),
    presets={"quick": QUICK, "paper": PAPER, "tiny": TINY},
    data=DataSource(load=lambda path, min_length: load_f1tenth(path, min_length=min_length),
                    fixed_split=F1TENTH_SPLIT, default_path=find_default_csv,
                    help="the F1TENTH log CSV (../shared/data/f1tenth/lab_rss1_test.csv)"),
    paper={n: {"error": e, "improvement": i} for n, (e, i) in PAPER_CAR_TABLE.items()},
    paper_title="\"Long-horizon prediction error for F1TENTH car\"; the EAC ablation for "
    "`hyperpm_eac`",
    description="The real F1TENTH driving logs with the data README's fixed split by run.",
    checks=(Check("hyperpm", "<=", 0.85, "const_l", paper=0.695),
            Check("hd_s", ">", 1.0, "const_s", paper=2.088),
            Check("hyperpm", "<", 1.0, "hyperpm_eac", paper=0.837)),
    sections=(Section("eac_ablation", "EAC ablation (paper: Table \"HyperPM and HyperPM − "
                      "EAC\", F1TENTH columns)", _eac, _render_eac),
              Section("sigma_ablation", "σ_robust ablation (paper: Table \"Prediction loss in "
                      "the F1TENTH task for different σ_robust values\")", _sigma,
                      _render_sigma, _sigma_figure),
              Section("load_transfer", "Interpretability: load transfer (paper: figure "
                      "\"Front tire normal force\")", _load, _render_load,
                      _load_figure)),
    figures=_figures, docs="docs/f1tenth.md")
