"""``hypermpc reproduce f1tenth``: train every predictor on the real logs -> evaluate -> report.

Writes into the output folder:

* ``runs/<name>/`` — one run per predictor of the preset: the paper's seven and the two
  extra σ_robust runs (``hyperpm_sigma0.05``, ``hyperpm_sigma0.2``);
* ``results.json`` — SPEC §7's ``prediction`` and ``timing`` sections (the paper's seven
  predictors on the test runs), plus ``settings``, ``training`` (validation errors, best
  epochs, final losses), ``paired`` win rates, ``checks`` (the issue's targets),
  ``eac_ablation``, ``sigma_ablation`` and ``load_transfer`` (the paper's
  interpretability figure: HyperPM's front-axle load against the physical one);
* ``report.md`` — the paper's tables with our numbers beside them, and ``figures/*.png``.

Nothing here selects anything on the test runs: illustration windows are chosen by a rule
on the logged acceleration only, and every model is the epoch with the best validation
error.
"""

from __future__ import annotations

import json
import math
import os
import resource
import time
from pathlib import Path

import numpy as np

from hypermpc._io import atomic_write_json, atomic_write_text
from hypermpc.data import DataError
from hypermpc.evaluation.figures import (
    plot_learning_curves,
    plot_load_transfer,
    plot_parameter_trajectories,
    plot_rollouts,
)
from hypermpc.evaluation.report import prediction_section, prediction_table
from hypermpc.models.car import GRAVITY, front_normal_force
from hypermpc.pipeline import evaluate_runs, load_system_data
from hypermpc.predictors import PREDICTOR_NAMES
from hypermpc.reproduce import paired_against, train_predictors
from hypermpc.systems.f1tenth.data import find_default_csv
from hypermpc.systems.f1tenth.experiment import (
    F1TENTH_SYSTEM,
    PAPER_CAR_TABLE,
    PAPER_SIGMA_TABLE,
    SIGMA_ABLATION,
)
from hypermpc.systems.f1tenth.load_transfer import (
    SAVGOL_ORDER,
    SAVGOL_WINDOW,
    fit_cg_height,
    longitudinal_acceleration,
    pearson,
    physical_front_normal_force,
    series_by_absolute_time,
)

__all__ = ["reproduce_f1tenth", "select_illustration_windows", "deterioration_pct"]

PAPER_ORDER = tuple(sorted(PAPER_CAR_TABLE, key=lambda n: PAPER_CAR_TABLE[n]["error"]))
"""The paper's F1TENTH models from best to worst (EAC ablation included)."""
HYPERPM_VS_CONST_L_TARGET = 0.85
"""Target of the issue: HyperPM's test error at most 0.85 × ``const_l``'s (paper 0.695)."""
CG_HEIGHT_PLAUSIBLE = (0.01, 0.15)
"""Range [m] of centre-of-gravity heights we call plausible for a 1/8-scale car."""
CG_HEIGHT_REFERENCE = 0.05
"""An assumed, typical CG height [m] of the car: only the size of the physical load transfer
drawn for reference in the figure and compared with the fitted one (not a measurement)."""


def deterioration_pct(error: float, reference: float) -> float:
    """The EAC table's "deterioration" of a model against HyperPM: ``100 (E − E_ref) / E``.

    The paper divides by the model's own error (check: HyperPM − EAC on the car,
    ``(0.0147 − 0.0123) / 0.0147 = 16.32 %``; ``hd_l``: ``10.22 %``).
    """
    return 100.0 * (error - reference) / error


def select_illustration_windows(a_x: np.ndarray, episodes: np.ndarray, count: int = 3
                                ) -> list[int]:
    """Pick test windows to plot by a rule that ignores every model's error.

    The window with the largest spread (standard deviation) of the logged longitudinal
    acceleration over its horizon in each run — strong braking and accelerating, where load
    transfer matters — at most one per run, runs in order.

    Args:
        a_x: ``[N, H]`` logged a_x over each window's horizon [m/s²].
        episodes: ``[N]`` run index of each window.
        count: windows wanted.
    """
    spread = np.std(a_x, axis=1)
    chosen = []
    for e in np.unique(episodes):
        idx = np.flatnonzero(episodes == e)
        chosen.append(int(idx[np.argmax(spread[idx])]))
    chosen.sort(key=lambda i: -spread[i])
    return sorted(chosen[:count])


def reproduce_f1tenth(out_dir: str | Path, preset_name: str = "quick", *,
                      data_path: str | Path | None = None, seed: int = 0,
                      progress_factory=None, log=print, workers: int | None = None,
                      reuse_runs: bool = False) -> dict:
    """Train, evaluate and report the F1TENTH prediction experiment on the real logs.

    Args:
        out_dir: output folder (``runs/<name>/``, ``figures/``, ``results.json``,
            ``report.md``).
        preset_name: ``quick``, ``paper`` or ``tiny`` (tests).
        data_path: the log CSV; default :func:`~hypermpc.systems.f1tenth.find_default_csv`.
        seed: training seed.
        progress_factory: ``(description) -> progress(total)`` for the trainer, or None.
        log: function printing one status line.
        workers: training processes for the models initialised from ``const_l``
            (default: one per CPU core, at most 2).
        reuse_runs: keep run directories of an earlier call whose training completed with
            the same predictor spec, preset and seed.

    Returns:
        The ``results.json`` payload.

    Raises:
        DataError: if no log is given and none is found, the file does not exist, or it is
            not a valid F1TENTH log.
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    data_path = _resolve_data(data_path)
    system = F1TENTH_SYSTEM
    preset = system.preset(preset_name)
    order = [s.name for s in preset.predictors]
    runs_dir = out / "runs"
    log(f"F1TENTH logs: {data_path}; training {len(order)} runs into {runs_dir}")
    outcomes = train_predictors(system, preset, data_path, runs_dir, seed=seed,
                                workers=workers, reuse_runs=reuse_runs,
                                progress_factory=progress_factory, log=log)
    t_trained = time.perf_counter()

    log("evaluating on the test runs ...")
    results = evaluate_runs(data_path, [runs_dir / n for n in order])
    main = {n: results[n] for n in PREDICTOR_NAMES if n in results}
    metrics = {n: r["metrics"] for n, r in main.items()}
    histories = {n: json.loads((runs_dir / n / "history.json").read_text()) for n in order}
    dataset, split = load_system_data(system, data_path, preset)
    dt = dataset.schema.sample_time
    test_runs = list(dataset.subset(split["test"]))
    a_x_runs = [longitudinal_acceleration(*ep.states.T, dt) for ep in test_runs]
    sigma = _sigma_ablation(outcomes, histories, results, data_path, runs_dir)
    t_evaluated = time.perf_counter()

    windows = main["hyperpm"]["windows"] if "hyperpm" in main else next(
        iter(main.values()))["windows"]
    a_x_windows = np.stack([a_x_runs[e][s + np.arange(windows.horizon)]
                            for e, s in zip(windows.episode, windows.start, strict=True)])
    l_r_const_l = float(np.asarray(main["const_l"]["predictor"].theta_const)[
        system.model.parameter_index("l_r")]) if "const_l" in main else float("nan")
    load = {n: _load_transfer(main[n], a_x_runs, a_x_windows, l_r_const_l,
                              preset.stride_test, preset.spec(n).n_reg)
            for n in ("hyperpm", "hyperpm_eac") if n in main}
    figures = _figures(out / "figures", main, histories, a_x_windows, load, test_runs,
                       system, dt)

    pred = prediction_section(metrics)
    payload = {
        "system": system.name, "preset": preset.name,
        "prediction": pred,
        "timing": {"total_s": 0.0, "train_total_s": t_trained - t_start,
                   "evaluation_s": t_evaluated - t_trained,
                   "train_s": {n: outcomes[n]["seconds"] for n in order}},
        "settings": {
            "data": str(data_path), "history": preset.history, "horizon": preset.horizon,
            "stride": preset.stride_test, "sample_time": dt, "split": split, "seed": seed,
            "epochs": {n: preset.train_config(n).epochs for n in order},
            "n_windows_test": len(windows),
            "test_minutes": sum(len(ep) for ep in test_runs) * dt / 60,
            "train_minutes": sum(len(ep) for ep in dataset.subset(split["train"])) * dt / 60,
        },
        "training": {n: _training_summary(outcomes[n], histories[n]) for n in order},
        "validation_error": {n: outcomes[n]["best_val_error"] for n in order},
        "paired": paired_against(main),
        "checks": _checks(pred),
        "eac_ablation": _eac_ablation(pred),
        "sigma_ablation": sigma,
        "load_transfer": {n: {k: v for k, v in d.items() if not k.startswith("_")}
                          for n, d in load.items()},
        "figures": [str(p.relative_to(out)) for p in figures],
    }
    payload["timing"]["report_s"] = time.perf_counter() - t_evaluated
    payload["timing"]["total_s"] = time.perf_counter() - t_start
    payload["timing"].update(_machine_load())
    payload = _json_safe(payload)
    atomic_write_json(out / "results.json", payload)
    atomic_write_text(out / "report.md", _report(payload, metrics, figures, out))
    log(f"wrote {out / 'results.json'} and {out / 'report.md'}")
    return payload


def _machine_load() -> dict:
    """CPU seconds of this process and its finished workers, and the load average: wall
    times on a shared machine are only comparable together with these."""
    usage = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    return {"cpu_s": sum(u.ru_utime + u.ru_stime for u in usage),
            "cpu_count": os.cpu_count(), "load_average_1_5_15": list(os.getloadavg())}


def _resolve_data(data_path: str | Path | None) -> Path:
    if data_path is None:
        found = find_default_csv()
        if found is None:
            raise DataError(
                "no F1TENTH log given and none found at ../shared/data/f1tenth/"
                "lab_rss1_test.csv (next to the working directory or the project checkout); "
                "pass the log CSV with --data PATH")
        return found
    path = Path(data_path)
    if not path.is_file():
        raise DataError(f"--data {path}: no such file; pass the F1TENTH log CSV "
                        "(lab_rss1_test.csv)")
    return path


def _training_summary(outcome: dict, history: dict) -> dict:
    records = history["history"]
    return {"best_val_error": outcome["best_val_error"], "best_epoch": history["best_epoch"],
            "epochs_run": len(records),
            "final_train_loss": records[-1]["train_loss"] if records else None,
            "final_val_error": records[-1]["val_error"] if records else None,
            "seconds": outcome["seconds"], "status": outcome["status"],
            "mode": outcome["mode"], "batch_size": outcome["batch_size"]}


def _checks(pred: dict) -> dict:
    def err(name: str) -> float:
        return pred[name]["error_mean"] if name in pred else float("nan")

    paper = {n: v["error"] for n, v in PAPER_CAR_TABLE.items()}
    ratio = err("hyperpm") / err("const_l")
    return {
        "hyperpm_vs_const_l": {
            "ours": ratio, "paper": paper["hyperpm"] / paper["const_l"],
            "target": f"<= {HYPERPM_VS_CONST_L_TARGET}",
            "met": bool(ratio <= HYPERPM_VS_CONST_L_TARGET)},
        "hd_s_worse_than_const_s": {
            "ours": [err("hd_s"), err("const_s")], "paper": [paper["hd_s"], paper["const_s"]],
            "target": "hd_s > const_s", "met": bool(err("hd_s") > err("const_s"))},
        "hyperpm_better_than_eac": {
            "ours": [err("hyperpm"), err("hyperpm_eac")],
            "paper": [paper["hyperpm"], paper["hyperpm_eac"]],
            "target": "hyperpm < hyperpm_eac", "met": bool(err("hyperpm") < err("hyperpm_eac"))},
    }


def _eac_ablation(pred: dict) -> dict:
    if "hyperpm" not in pred:
        return {}
    ours_ref = pred["hyperpm"]["error_mean"]
    paper_ref = PAPER_CAR_TABLE["hyperpm"]["error"]
    out = {}
    for name in ("hyperpm", "hyperpm_eac", "hd_l"):
        if name not in pred:
            continue
        e, p = pred[name]["error_mean"], PAPER_CAR_TABLE[name]["error"]
        out[name] = {"error": e, "deterioration_pct": deterioration_pct(e, ours_ref),
                     "paper_error": p, "paper_deterioration_pct": deterioration_pct(p, paper_ref)}
    return out


def _sigma_ablation(outcomes: dict, histories: dict, results: dict, data_path, runs_dir: Path
                    ) -> dict:
    """σ_robust -> final train loss, best validation error, noise-free train/test errors."""
    names = {s: n for s, n in SIGMA_ABLATION.items() if n in results}
    if not names:
        return {}
    # The training objective carries the σ noise and the n_reg penalty; the noise-free
    # train-split error (the validation metric) separates fitting from regularisation.
    train_eval = evaluate_runs(data_path, [runs_dir / n for n in names.values()],
                               split="train")
    out = {}
    for sigma, name in sorted(names.items()):
        records = histories[name]["history"]
        paper = PAPER_SIGMA_TABLE.get(sigma, {})
        out[f"{sigma:g}"] = {
            "run": name, "sigma_robust": sigma,
            "final_train_loss": records[-1]["train_loss"] if records else None,
            "best_val_error": outcomes[name]["best_val_error"],
            "best_epoch": histories[name]["best_epoch"],
            "train_error_noise_free": float(np.mean(train_eval[name]["errors"])),
            "test_error": float(np.mean(results[name]["errors"])),
            "paper_train_loss": paper.get("train"), "paper_val_loss": paper.get("val"),
        }
    return out


def _load_transfer(result: dict, a_x_runs: list[np.ndarray], a_x_windows: np.ndarray,
                   l_r_const_l: float, stride: int, n_reg: float) -> dict:
    """HyperPM's front load ``m g l_r(t)/L`` against the physical load transfer.

    θ is taken at each window's horizon samples (``theta_half[:, 2k]`` = sample ``k``) and
    compared with the logged ``a_x`` at the same absolute samples of the run. A time series
    per run is assembled two ways (:func:`series_by_absolute_time`): ``freshest`` — each
    sample from the latest window covering it (lead 0 … stride − 1, the forecast an MPC
    uses in its first stages; the primary numbers) — and ``all_leads`` — the mean of every
    window's forecast of that sample (lead 0 … H − 1).

    ``h_cg`` is fitted on the pooled ``freshest`` series of all test runs with
    ``l_r,const`` = HyperPM's own θ_const (the static value its l_r(t) varies around; it
    is trained, so it drifts from ``const_l``'s, whose F_zf is the flat reference line).

    ``reference_penalty``: what an l_r modulation of the physical size (CG height
    :data:`CG_HEIGHT_REFERENCE`; ``Δ_lr = −h a_x / (g l_r)`` since F_zf ∝ l_r) would add to
    the training loss through the L1 term ``n_reg · mean |Δ|`` (mean over all P parameters).
    """
    model = result["predictor"].model
    i_lr = model.parameter_index("l_r")
    windows = result["windows"]
    theta = result["theta_half"][:, ::2]  # [N, H, P] at the state samples
    theta_const = np.asarray(result["predictor"].theta_const, dtype=float)
    l_r = theta[..., i_lr]
    l_r_static = float(theta_const[i_lr])
    series = {}
    for mode, max_lead in (("freshest", stride), ("all_leads", None)):
        runs = []
        for e in range(len(a_x_runs)):
            mask = windows.episode == e
            if not mask.any():
                continue
            samples, l_r_series = series_by_absolute_time(l_r[mask], windows.start[mask],
                                                          max_lead)
            runs.append({"run": e, "samples": samples, "l_r": l_r_series,
                         "f_zf": front_normal_force(l_r_series),
                         "a_x": a_x_runs[e][samples]})
        series[mode] = runs
    pooled = {mode: (np.concatenate([r["f_zf"] for r in runs]),
                     np.concatenate([r["a_x"] for r in runs])) for mode, runs in series.items()}
    fit = fit_cg_height(*pooled["freshest"], l_r_static)
    sign = math.copysign(1.0, fit.h_cg) if fit.h_cg != 0 else float("nan")
    f_zf_windows = front_normal_force(l_r)
    lead_corr = np.array([pearson(f_zf_windows[:, k], -a_x_windows[:, k])
                          for k in range(l_r.shape[1])])
    variation = np.std(theta / theta_const, axis=(0, 1))
    top = np.argsort(-variation)[:6]
    a_x_fresh = pooled["freshest"][1]
    delta_reference = np.abs(CG_HEIGHT_REFERENCE * a_x_fresh / (GRAVITY * l_r_static))
    return {
        "l_r_const_l": l_r_const_l,
        "f_zf_const_l": float(front_normal_force(l_r_const_l)),
        "l_r_static": l_r_static,
        "l_r_predicted": {"mean": float(l_r.mean()), "std": float(l_r.std()),
                          "min": float(l_r.min()), "max": float(l_r.max())},
        "h_cg_m": fit.h_cg,
        "h_cg_plausible": bool(CG_HEIGHT_PLAUSIBLE[0] <= fit.h_cg <= CG_HEIGHT_PLAUSIBLE[1]),
        "h_cg_free_m": fit.h_cg_free, "l_r_static_free_m": fit.l_r_static_free,
        "rms_residual_n": fit.rms_residual, "n_samples": fit.n_samples,
        "h_cg_reference_m": CG_HEIGHT_REFERENCE,
        "fraction_of_reference_load_transfer": fit.h_cg / CG_HEIGHT_REFERENCE,
        # corr(F_hpm, F_phys(h_cg)) = sign(h_cg) · corr(F_hpm, −a_x): F_phys is affine in a_x
        "pearson": {mode: sign * pearson(f, -a) for mode, (f, a) in pooled.items()},
        "pearson_vs_minus_a_x": {mode: pearson(f, -a) for mode, (f, a) in pooled.items()},
        "pearson_per_run": [pearson(r["f_zf"], -r["a_x"]) for r in series["freshest"]],
        "pearson_by_lead": lead_corr.tolist(),
        "std_f_zf_hyperpm_n": float(np.std(pooled["freshest"][0])),
        "std_f_zf_physical_reference_n": float(np.std(physical_front_normal_force(
            l_r_static, a_x_fresh, CG_HEIGHT_REFERENCE))),
        "std_a_x": float(np.std(a_x_fresh)),
        "parameter_variation": {model.parameter_names[i]: float(variation[i]) for i in top},
        "reference_mean_abs_delta_l_r": float(delta_reference.mean()),
        "reference_penalty": float(n_reg * delta_reference.mean() / model.n_params),
        "_series": series["freshest"],
    }


def _figures(fig_dir: Path, results: dict, histories: dict, a_x_windows: np.ndarray,
             load: dict, test_runs: list, system, dt: float) -> list[Path]:
    first = results["hyperpm"] if "hyperpm" in results else next(iter(results.values()))
    windows = first["windows"]
    chosen = select_illustration_windows(a_x_windows, windows.episode)
    t = np.arange(windows.horizon) * dt
    labels = [f"test run {test_runs[windows.episode[i]].id}, samples {windows.start[i]}–"
              f"{windows.start[i] + windows.horizon - 1}" for i in chosen]
    truth = windows.states[chosen]
    preds = {n: r["predicted"][chosen] for n, r in results.items()}
    span = [(truth[..., s].min(), truth[..., s].max()) for s in range(truth.shape[2])]
    # diverging baselines would hide the rest: limit to the truth's range ± 50 %
    ylims = [(lo - 0.5 * (hi - lo) - 0.1, hi + 0.5 * (hi - lo) + 0.1) for lo, hi in span]
    paths = [plot_rollouts(fig_dir / "prediction_rollouts.png", t, truth, preds,
                           ["v_x [m/s]", "v_y [m/s]", "r [rad/s]"], labels, ylims)]
    if "hyperpm" in results:
        r = results["hyperpm"]
        i_lr = system.model.parameter_index("l_r")
        paths.append(plot_parameter_trajectories(
            fig_dir / "hyperpm_l_r.png", t, r["theta_half"][chosen][:, ::2],
            system.model.parameter_names, a_x_windows[chosen], "logged a_x [m/s²]",
            np.asarray(r["predictor"].theta_const), labels, show=[i_lr],
            title="HyperPM's l_r over the horizon vs the logged longitudinal acceleration",
            hidden_limits=None))
    if "hyperpm" in load:
        lt = load["hyperpm"]
        runs = [{"t": r["samples"] * dt, "hyperpm": r["f_zf"],
                 "physical": physical_front_normal_force(lt["l_r_static"], r["a_x"],
                                                         lt["h_cg_m"]),
                 "reference": physical_front_normal_force(lt["l_r_static"], r["a_x"],
                                                          lt["h_cg_reference_m"])}
                for r in lt["_series"]]
        run_labels = [f"test run {test_runs[r['run']].id}" for r in lt["_series"]]
        paths.append(plot_load_transfer(
            fig_dir / "load_transfer.png", runs, lt["f_zf_const_l"], run_labels,
            {"physical": f"physical, fitted h_cg = {lt['h_cg_m']:.4f} m",
             "reference": f"physical, assumed h_cg = {lt['h_cg_reference_m']:.2f} m",
             "hyperpm": "HyperPM: m g l_r(t) / L (freshest forecast, lead 0–4)",
             "constant": "constant model (const_l)"},
            np.asarray(lt["pearson_by_lead"]), dt))
    main_hist = {n: histories[n]["history"] for n in results}
    paths.append(plot_learning_curves(fig_dir / "learning_curves.png", main_hist,
                                      title="Learning curves (validation error: model "
                                      "selection)"))
    sigma_hist = {f"σ_robust {s:g} ({n})": histories[n]["history"]
                  for s, n in sorted(SIGMA_ABLATION.items()) if n in histories}
    if sigma_hist:
        paths.append(plot_learning_curves(fig_dir / "sigma_ablation.png", sigma_hist,
                                          title="σ_robust ablation: HyperPM learning curves"))
    return paths


def _json_safe(obj):
    """Python floats/ints/lists only, and ``None`` for NaN/inf (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


# ----------------------------------------------------------------------------- report


def _f(value, spec: str = ".4g") -> str:
    return "—" if value is None else format(value, spec)


def _report(payload: dict, metrics: dict, figures: list[Path], out: Path) -> str:
    s = payload["settings"]
    differences = [_data_difference(s["train_minutes"], s["test_minutes"]), *_DIFFERENCES]
    pred = payload["prediction"]
    lines = [
        f"# F1TENTH — long-horizon prediction on the real logs ({payload['preset']} preset)",
        "",
        f"Logs `{Path(s['data']).name}`, split by run: train {s['split']['train']} "
        f"({s['train_minutes']:.1f} min of driving), validation {s['split']['val']}, test "
        f"{s['split']['test']} ({s['test_minutes']:.1f} min, {s['n_windows_test']} windows). "
        f"Windows of {s['history']} history + {s['horizon']} predicted samples at 100 Hz, "
        f"stride {s['stride']}. Error = per-window mean of (v̂_x − v_x)² + (v̂_y − v_y)² + "
        "(r̂ − r)² over the horizon and the three states (t = 0 included), mean ± std over "
        "test windows (SPEC §5); improvement against `const_s`. Every model is its epoch "
        "with the best validation error.",
        "",
        "## Prediction error (paper: Table \"Long-horizon prediction error for F1TENTH car\")",
        "",
        prediction_table(metrics, PAPER_CAR_TABLE, reference="const_s"),
        "",
        "`hyperpm_eac` is the paper's EAC-ablation row (\"HyperPM − EAC\"), not in its main "
        "table.",
        "",
        "## Checks of the targets",
        "",
    ]
    lines += _check_lines(payload["checks"])
    lines += ["", "### Orderings that differ from the paper's", ""]
    lines += _ordering_lines(pred, payload["training"])
    lines += ["", "### Training (model selection on the validation runs)", ""]
    lines += _training_table(payload["training"])
    if payload.get("paired"):
        lines += ["", "Paired comparison on the same test windows — fraction of windows where "
                  "`hyperpm`'s error is lower: " + ", ".join(
                      f"vs `{n}` {v:.2f}" for n, v in payload["paired"].items()) + "."]
    lines += ["", "## EAC ablation (paper: Table \"HyperPM and HyperPM − EAC\", F1TENTH "
              "columns)", ""]
    lines += _eac_lines(payload["eac_ablation"])
    lines += ["", "## σ_robust ablation (paper: Table \"Prediction loss in the F1TENTH task "
              "for different σ_robust values\")", ""]
    lines += _sigma_lines(payload["sigma_ablation"], payload["settings"]["epochs"])
    lines += ["", "## Interpretability: load transfer (paper: figure \"Front tire normal "
              "force\")", ""]
    lines += _load_lines(payload["load_transfer"], payload["training"])
    lines += ["", "## Why our numbers differ from the paper's", ""] + differences
    if payload["preset"] == "quick":
        lines += [_QUICK_NOTE]
    notes = [f"`{n}`: {t['status']}" for n, t in payload["training"].items()
             if not t["status"].startswith("completed")]
    if notes:
        lines += ["", "## Training notes", ""] + [f"- {n}" for n in notes]
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.relative_to(out)})" for p in figures]
    lines += [
        "", "`prediction_rollouts`: per test run the window with the largest spread of the "
        "logged a_x (a rule that ignores every model's error). `hyperpm_l_r`: HyperPM's l_r "
        "over those windows (dashed: its θ_const) above the logged a_x. `load_transfer`: "
        "whole test runs (the freshest forecast changes every 5 samples, hence the saw-tooth), "
        "right: both standardised per run to compare their shapes. `learning_curves`, "
        "`sigma_ablation`: per-epoch training loss (single-step models: a one-step loss, not "
        "comparable) and validation error from `runs/<name>/history.json`."]
    t = payload["timing"]
    lines += ["", "## Timing", "",
              f"Total {t['total_s']:.0f} s ({t['total_s'] / 60:.1f} min): training "
              f"{t['train_total_s']:.0f} s (two processes after `const_l`/`const_s`), "
              f"evaluation {t['evaluation_s']:.0f} s, figures and report {t['report_s']:.0f} s. "
              "Training per run (wall time in its process): " + ", ".join(
                  f"`{k}` {v:.0f} s" for k, v in t["train_s"].items()) + ".",
              "", f"CPU time of all processes {t['cpu_s']:.0f} s on {t['cpu_count']} cores; "
              "load average at the end (1, 5, 15 min): "
              + ", ".join(f"{v:.1f}" for v in t["load_average_1_5_15"])
              + ". A load above the core count means other jobs shared the machine and "
              "stretched the wall times.",
              "", "Raw numbers: `results.json`.", ""]
    return "\n".join(lines)


def _check_lines(checks: dict) -> list[str]:
    c = checks["hyperpm_vs_const_l"]
    d = checks["hd_s_worse_than_const_s"]
    e = checks["hyperpm_better_than_eac"]

    def met(x):
        return "met" if x["met"] else "**not met**"

    return [
        f"- `hyperpm` / `const_l` = {c['ours']:.3f} (target {c['target']}; paper "
        f"{c['paper']:.3f}): {met(c)}",
        f"- `hd_s` worse than `const_s`: {d['ours'][0]:.4g} vs {d['ours'][1]:.4g} (paper "
        f"{d['paper'][0]} vs {d['paper'][1]}): {met(d)}",
        f"- `hyperpm` better than `hyperpm_eac`: {e['ours'][0]:.4g} vs {e['ours'][1]:.4g} "
        f"(paper {e['paper'][0]} vs {e['paper'][1]}): {met(e)}",
    ]


def _ordering_lines(pred: dict, training: dict) -> list[str]:
    names = [n for n in PAPER_ORDER if n in pred]
    ours = sorted(names, key=lambda n: pred[n]["error_mean"])
    lines = ["- paper (best first): " + " < ".join(f"`{n}`" for n in names),
             "- ours (best first): " + " < ".join(f"`{n}`" for n in ours)]
    swapped = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]
               if pred[a]["error_mean"] > pred[b]["error_mean"]]
    if not swapped:
        return lines + ["", "Every pair is ordered as in the paper."]
    lines += ["", "Every pair the paper orders the other way, with the validation errors (the "
              "model-selection split, two runs) as evidence of whether the trained models or "
              "our three test runs cause the swap:", "",
              "| paper: better < worse | paper | ours, test | ours, validation | validation "
              "orders them |", "|---|---|---|---|---|"]
    for a, b in swapped:
        va, vb = training[a]["best_val_error"], training[b]["best_val_error"]
        agree = "as our test runs" if va > vb else "as the paper (swap only on test)"
        lines.append(f"| `{a}` < `{b}` | {PAPER_CAR_TABLE[a]['error']} < "
                     f"{PAPER_CAR_TABLE[b]['error']} | {pred[a]['error_mean']:.4g} > "
                     f"{pred[b]['error_mean']:.4g} | {va:.4g} vs {vb:.4g} | {agree} |")
    if "res" in pred and any("res" in pair for pair in swapped):
        t = training["res"]
        early = t["best_epoch"] + 1 <= 0.25 * t["epochs_run"]
        lines += ["", f"`res` is the largest departure from the paper (its best model there, "
                  f"0.0091): best validation error {_f(t['best_val_error'])} at epoch "
                  f"{t['best_epoch'] + 1} of {t['epochs_run']}, final {_f(t['final_val_error'])}"
                  f", final training loss {_f(t['final_train_loss'])}"
                  + (" — it stops improving early: the residual network (one layer of 64, on "
                     "the state and control only) finds little in ten training runs that "
                     "carries over to other runs, where the paper trained it on far more "
                     "driving" if early else "")
                  + " (see `figures/learning_curves.png`)."]
    return lines


def _training_table(training: dict) -> list[str]:
    head = ["run", "mode", "batch", "epochs", "best epoch", "best val error",
            "final val error", "final train loss", "time [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n, t in training.items():
        lines.append("| " + " | ".join([
            f"`{n}`", t["mode"], str(t["batch_size"]), str(t["epochs_run"]),
            str(t["best_epoch"] + 1), _f(t["best_val_error"]), _f(t["final_val_error"]),
            _f(t["final_train_loss"]), f"{t['seconds']:.0f}"]) + " |")
    lines += ["", "Training loss = the training objective (HyperPM: with the σ_robust noise "
              "and the n_reg penalty), mean over the last epoch; validation error = the test "
              "metric on the validation runs."]
    return lines


def _eac_lines(eac: dict) -> list[str]:
    if not eac:
        return ["(not run)"]
    lines = ["| model | error (ours) | deterioration vs `hyperpm` [%] | error (paper) | "
             "deterioration (paper) [%] |", "|---|---|---|---|---|"]
    for n, r in eac.items():
        ours, paper = (("—", "—") if n == "hyperpm" else
                       (f"{r['deterioration_pct']:.2f}", f"{r['paper_deterioration_pct']:.2f}"))
        lines.append(f"| `{n}` | {r['error']:.4g} | {ours} | {r['paper_error']} | {paper} |")
    lines += ["", "Deterioration = 100 (E − E_HyperPM) / E, the paper's definition (its "
              "printed 16.32 % and 10.22 % follow from it; from the rounded errors above the "
              "first is 16.33 %)."]
    h, e = eac["hyperpm"]["error"], eac.get("hyperpm_eac", {}).get("error")
    if e is not None:
        lines += ["", "Removing the planned controls " + (
            "makes HyperPM worse, as in the paper." if e > h else
            "does **not** make HyperPM worse here, unlike the paper.")]
    return lines


def _sigma_lines(sigma: dict, epochs: dict) -> list[str]:
    if not sigma:
        return ["(not run)"]
    lines = ["| σ_robust | run | final train loss | best val error | noise-free train error "
             "| test error | train (paper) | validation (paper) |",
             "|---|---|---|---|---|---|---|---|"]
    for key, r in sigma.items():
        lines.append(f"| {key} | `{r['run']}` | {_f(r['final_train_loss'])} | "
                     f"{_f(r['best_val_error'])} | {_f(r['train_error_noise_free'])} | "
                     f"{_f(r['test_error'])} | {_f(r['paper_train_loss'])} | "
                     f"{_f(r['paper_val_loss'])} |")
    runs = [r["run"] for r in sigma.values()]
    schedule = sorted({epochs[n] for n in runs})
    by_val = min(sigma.values(), key=lambda r: r["best_val_error"])
    train = [sigma[k]["train_error_noise_free"] for k in sorted(sigma, key=float)]
    monotone = all(a <= b for a, b in zip(train, train[1:], strict=False))
    lines += [
        "", f"All three runs use the same schedule ({', '.join(map(str, schedule))} epochs) "
        "and seed; only σ_robust differs. \"Final train loss\" is the training objective "
        "(with the σ noise and the n_reg penalty) over the last epoch, the quantity closest to "
        "the paper's train column; the noise-free train error is the validation metric on "
        "the training runs. The test error is shown for information only — σ_robust was not "
        "chosen on it.",
        "", f"Best validation error: σ_robust = {by_val['sigma_robust']:g} (paper: 0.2). "
        + ("As in the paper, the less noise, the lower the noise-free training error."
           if monotone else "Unlike the paper, the training error does not fall "
           "monotonically as σ_robust shrinks."),
    ]
    return lines


def _load_lines(load: dict, training: dict) -> list[str]:
    if "hyperpm" not in load:
        return ["(HyperPM not trained)"]
    lt = load["hyperpm"]
    r_fresh, r_all = lt["pearson"]["freshest"], lt["pearson"]["all_leads"]
    lead = lt["pearson_by_lead"]
    picks = [0, len(lead) // 4, len(lead) // 2, 3 * len(lead) // 4, len(lead) - 1]
    strength = ("strong" if abs(r_fresh) >= 0.7 else "moderate" if abs(r_fresh) >= 0.4
                else "weak")
    fraction = lt["fraction_of_reference_load_transfer"]
    pred = lt["l_r_predicted"]
    lines = [
        "HyperPM's single-track model loads the front axle with F_zf = m g l_r / L; the "
        "physical model of load transfer is F_zf = (m g l_r,const − m h_cg a_x) / L with "
        "a_x = v̇_x − r v_y from the logs (Savitzky–Golay derivative of v_x, and v_y, r "
        f"smoothed alike: window {SAVGOL_WINDOW} samples, order {SAVGOL_ORDER}, per run; it "
        "keeps the driving content below ≈ 2 Hz and removes a 5 Hz vibration that HyperPM's "
        "8-point spline cannot follow — chosen on the training runs' spectrum). "
        f"l_r,const = HyperPM's own θ_const, {lt['l_r_static']:.4f} m: θ_const is trained "
        f"with the network and has moved from `const_l`'s {lt['l_r_const_l']:.4f} m (the "
        f"flat line of the figure, F_zf = {lt['f_zf_const_l']:.2f} N). HyperPM's l_r on "
        f"the test windows: mean {pred['mean']:.4f} m, std {pred['std']:.5f} m, range "
        f"{pred['min']:.4f}–{pred['max']:.4f} m.",
        "",
        "**Which times.** A window starting at sample s predicts θ at its horizon samples "
        "s + k (k = lead, 0–84; `theta_half[:, 2k]`), compared with the logged a_x at the "
        "same absolute samples s + k of the run. One time series per test run takes each "
        "sample from the latest window covering it (lead 0–4 at stride 5: the freshest "
        "forecast, the one an MPC's first stages use) — the primary numbers and the figure; "
        "averaging every window's forecast of a sample (leads 0–84) gives the secondary "
        "number.",
        "",
        f"- **h_cg (least squares, l_r,const fixed): {lt['h_cg_m']:.4f} m** — "
        + ("physically plausible (the car's centre of gravity is a few cm high)."
           if lt["h_cg_plausible"] else
           "**not physically plausible**: the car's centre of gravity is a few cm high (we "
           f"call {CG_HEIGHT_PLAUSIBLE[0]}–{CG_HEIGHT_PLAUSIBLE[1]} m plausible).")
        + f" HyperPM's l_r variation carries {100 * fraction:.1f} % of the load transfer a "
        f"CG height of {lt['h_cg_reference_m']:.2f} m would give (std of its F_zf "
        f"{lt['std_f_zf_hyperpm_n']:.3f} N against {lt['std_f_zf_physical_reference_n']:.2f} "
        f"N; std a_x {lt['std_a_x']:.2f} m/s²). With the static l_r fitted too: h_cg = "
        f"{lt['h_cg_free_m']:.4f} m, l_r,static = {lt['l_r_static_free_m']:.4f} m. "
        f"{lt['n_samples']} samples.",
        f"- **Pearson r(HyperPM F_zf, physical F_zf) = {r_fresh:.3f}** (freshest forecast; "
        f"{strength}); {r_all:.3f} averaged over all leads; per test run "
        + ", ".join(f"{v:.2f}" for v in lt["pearson_per_run"]) + ". The physical F_zf is "
        "affine in a_x, so r = ±r(F_zf, −a_x) whatever h_cg (the sign of h_cg).",
        "- By lead (all test windows, HyperPM's F_zf at lead k vs −a_x at s + k): "
        + ", ".join(f"k = {k}: {lead[k]:.2f}" for k in picks)
        + f"; highest at k = {int(np.nanargmax(lead))} ({np.nanmax(lead):.2f}).",
        "- HyperPM's largest parameter variations (std of θ/θ_const over all test windows "
        "and horizon samples): " + ", ".join(
            f"{n} {v:.3f}" for n, v in lt["parameter_variation"].items()) + ".",
    ]
    if "hyperpm_eac" in load:
        e = load["hyperpm_eac"]
        lines.append(f"- `hyperpm_eac` (no planned controls) for comparison: r = "
                     f"{e['pearson']['freshest']:.3f} (freshest), h_cg = {e['h_cg_m']:.4f} m.")
    reproduced = r_fresh >= 0.4 and lt["h_cg_plausible"]
    verdict = (
        f"The paper calls the correlation strong. Ours is {strength} ({r_fresh:.2f}) and the "
        "fitted CG height is plausible: HyperPM's l_r follows the load transfer."
        if reproduced else
        f"The paper calls the correlation strong. Ours is {strength} ({r_fresh:.2f})"
        + (", so HyperPM's l_r does move *in step with* the load transfer, but " if
           r_fresh >= 0.4 else ", and ")
        + f"its amplitude corresponds to a CG height of {lt['h_cg_m'] * 1000:.1f} mm: the "
        "load-transfer interpretation is **not reproduced** in size. HyperPM makes its "
        "corrections mainly through the parameters listed above instead. A plausible "
        "reason is the L1 penalty: a physical-size modulation of l_r (mean |Δ_lr| = "
        f"{100 * lt['reference_mean_abs_delta_l_r']:.1f} % at h_cg = "
        f"{lt['h_cg_reference_m']:.2f} m) would add n_reg · mean|Δ| = "
        f"{lt['reference_penalty']:.2g} to the training loss, "
        f"{100 * lt['reference_penalty'] / training['hyperpm']['best_val_error']:.0f} % of "
        "HyperPM's validation error, which the fit would have to earn back.")
    lines += [
        "", verdict + " Caveats: in this single-track model the tyre force is F_z · μ, so "
        "scaling a peak factor D is indistinguishable from scaling that axle's load, and "
        "l_r also sets the yaw-moment arms (l_f = L − l_r) and the rear slip angle; the "
        "n_reg L1 penalty charges every |Δ|, so the network spends deviations where they pay "
        "most. A correlation of l_r with −a_x cannot separate these roles.",
    ]
    return lines


PAPER_TRAIN_MINUTES = 0.7 * 36
"""The paper's training data: 70 % of 36 minutes of driving."""


def _data_difference(train_minutes: float, test_minutes: float) -> str:
    return (
        f"- **{PAPER_TRAIN_MINUTES / train_minutes:.0f} times less training data.** Only the "
        "paper's *test* file is public (`lab_rss1_test.csv`, 15 runs, 3.3 min). We split it "
        f"by run (data README): ten runs ({train_minutes:.1f} min of driving) for "
        "training, two for validation, three "
        f"({test_minutes:.1f} min) for testing. The paper trained on 70 % of 36 min "
        f"(≈ {PAPER_TRAIN_MINUTES:.0f} min) and tested on 3.6 min. Every model sees a far "
        "smaller part of the vehicle's envelope, so all errors are higher than the paper's "
        "and the data-hungry models (`res`, `hd_l`) lose most. Our test set is three runs, so "
        "single runs weigh heavily in the mean (compare the medians and the paired win "
        "rates).")


_DIFFERENCES = [
    "- **Model fixes.** The reference code's car model has a rear slip angle with l_f "
    "instead of l_r, a front wheel speed with l_r instead of l_f and a flipped sign of the "
    "Magic Formula's E (reference §5.2–5.3); SPEC §6 asks us not to copy them, so our "
    "single-track model is not the one behind the paper's numbers (nominal values adapted, "
    "see `hypermpc.models.car`).",
    "- **No per-method grid search.** The paper tuned each method's architecture and batch "
    "size on the validation set; we use the values of its appendix tables as they are.",
    "- **Test-time history.** We feed the last 50 samples before each window; the "
    "reference test script feeds the oldest 50 of a 100-sample buffer (a bug, reference "
    "§6.1), which may have shaped the published numbers.",
]

_QUICK_NOTE = (
    "- **Quick preset.** 120 epochs (60 for `const_l`, `const_s`, `hd_s`) with a cosine "
    "learning-rate decay from 5e-3 instead of the paper's 2000 epochs at 5e-4, so that all "
    "nine runs fit in 20 minutes on 2 CPU cores; 200 epochs gave validation errors 0.00796 "
    "(`hyperpm`) and 0.00829 (`hd_l`) instead of 0.00808 and 0.00879 (seed 0, measured on "
    "the validation runs only). `--preset paper` uses 2000 epochs.")
