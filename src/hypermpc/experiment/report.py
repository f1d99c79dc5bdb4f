"""``report.md`` assembled from ``results.json``: the generic sections of every system and
the system's own ones. Every number in the text comes from the results payload."""

from __future__ import annotations

from pathlib import Path

from hypermpc.evaluation.report import prediction_table
from hypermpc.experiment.checks import render_checks
from hypermpc.experiment.system import ClosedLoop, System
from hypermpc.experiment.tables import Table, code, fmt

__all__ = ["render_report", "render_seeds_report", "fmt"]


def _over_period(m: dict) -> str:
    value = m.get("over_period_step_fraction")  # absent from results of older versions
    return "–" if value is None else f"{100 * value:.1f}"


def _pct(value) -> str:
    return "–" if value is None else f"{100 * value:.0f}"


def _header(system: System, payload: dict) -> list[str]:
    s = payload["settings"]
    split = s["split"]
    sizes = ", ".join(f"{k} {len(v)} ({s['minutes'][k]:.1f} min)" for k, v in split.items())
    return [
        f"# {system.title} ({payload['preset']} preset)", "",
        (system.description + " " if system.description else "")
        + f"Data `{Path(s['data']).name}`: {s['n_episodes']} episodes split by episode "
        f"({sizes}). Windows of {s['history']} history + {s['horizon']} predicted samples at "
        f"{1 / s['sample_time']:g} Hz, strides {s['strides']['train']} / "
        f"{s['strides']['val']} / {s['strides']['test']} (train / validation / test). Error "
        "= per-window weighted squared error averaged over the horizon (t = 0 included) and "
        f"the states ({', '.join(system.model.state_names)}), mean ± std over the "
        f"{s['n_windows_test']} test windows (the paper's metric); improvement against "
        f"`{system.reference}`. Every model is its epoch with the best validation error.", ""]


def _ordering(system: System, payload: dict) -> list[str]:
    pred, training = payload["prediction"], payload["training"]
    names = sorted((n for n in pred if system.paper.get(n, {}).get("error") is not None),
                   key=lambda n: system.paper[n]["error"])
    if len(names) < 2:
        return []
    ours = sorted(names, key=lambda n: pred[n]["error_mean"])
    lines = ["### Ordering", "", "- paper (best first): " + " < ".join(f"`{n}`" for n in names),
             "- ours (best first): " + " < ".join(f"`{n}`" for n in ours), ""]
    swapped = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]
               if pred[a]["error_mean"] > pred[b]["error_mean"]]
    if not swapped:
        return lines + ["Every pair is ordered as in the paper.", ""]
    rows = []
    for a, b in swapped:
        va, vb = training[a]["best_val_error"], training[b]["best_val_error"]
        agree = ("—" if va is None or vb is None else
                 "as our test episodes" if va > vb else "as the paper (swap only on test)")
        rows.append((f"{code(a)} < {code(b)}",
                     f"{system.paper[a]['error']} < {system.paper[b]['error']}",
                     f"{pred[a]['error_mean']:.4g} > {pred[b]['error_mean']:.4g}",
                     f"{fmt(va)} vs {fmt(vb)}", agree))
    table = Table(("paper: better < worse", "paper", "ours, test", "ours, validation",
                   "validation orders them"), rows)
    return lines + ["Every pair the paper orders the other way, with the validation errors "
                    "(the model-selection split) as evidence of whether the trained models or "
                    "the test episodes cause the swap:", "", *table.markdown(), ""]


def training_status(result: dict) -> str:
    """A training job's status for people: ``completed``, ``completed (reused)``, ..."""
    return f"{result['status']}{' (reused)' if result.get('reused') else ''}"


def _training(system: System, payload: dict) -> list[str]:
    table = Table(("run", "mode", "batch", "epochs", "best epoch", "best val error",
                   "final val error", "final train loss", "status", "time [s]"),
                  [(code(n), t["mode"], str(t["batch_size"]), str(t["epochs_run"]),
                    str(t["best_epoch"] + 1), fmt(t["best_val_error"]),
                    fmt(t["final_val_error"]), fmt(t["final_train_loss"]),
                    training_status(t),
                    f"{t['seconds']:.0f}") for n, t in payload["training"].items()])
    lines = ["### Training (model selection on the validation split)", "", *table.markdown()]
    lines += ["", "Training loss = the training objective (with HyperPM's σ_robust noise and "
              "n_reg penalty), mean over the last epoch; validation error = the test metric on "
              "the validation split; best epoch 0 = no epoch improved on the initial weights.",
              ""]
    paired = payload.get("paired")
    if paired:
        lines += ["Paired comparison on the same test windows — fraction of windows where "
                  f"{code(system.proposed)}'s error is lower: " + ", ".join(
                      f"vs `{n}` {v:.2f}" for n, v in paired.items()) + ". The mean error "
                  "of a long-horizon rollout is dominated by the few windows where it "
                  "diverges (std ≫ mean); the median and the win rates show the typical "
                  "window.", ""]
    return lines


def _closed_loop(task: ClosedLoop, key: str, payload: dict) -> list[str]:
    rows, settings = payload.get(key), payload.get(f"{key}_settings")
    if not rows:
        return []
    lines = [f"## {task.title}", ""]
    if task.describe is not None:
        lines += [task.describe(settings), ""]
    lines += ["Settings: " + ", ".join(f"{k} = {v}" for k, v in settings.items()) + ". Cost, "
              "success and failure as the task defines them (mean ± std over the episodes; a "
              "solver failure is an episode with at least one failed solve, after which the "
              "shifted previous plan is applied); times per control step on this machine; "
              "over the period: steps whose inference and solve took longer than the control "
              "period.", ""]
    cells = []
    for name, m in rows.items():
        paper = task.paper.get(name, {})
        cells.append((code(name), f"{m['cost_mean']:.2f} ± {m['cost_std']:.2f}",
                      _pct(m["success_rate"]), _pct(m["solver_failure_rate"]),
                      f"{100 * m['failed_step_fraction']:.1f}",
                      f"{m['solve_ms_median']:.2f} ({m['solve_ms_p95']:.1f})",
                      f"{m['inference_ms_median']:.3f}", _over_period(m),
                      f"{paper.get('cost') or '–'}", _pct(paper.get("success")),
                      _pct(paper.get("failures"))))
    lines += Table(("controller", "cost", "success [%]", "solver failure [% episodes]",
                    "failed steps [%]", "solve [ms] median (p95)", "inference [ms]",
                    "over the period [% steps]", "paper cost", "paper success [%]",
                    "paper failure [%]"), cells).markdown()
    metrics = next(iter(rows.values())).get("metrics", [])
    if metrics:
        lines += ["", "The task's own measures, mean over the episodes (median):", ""]
        lines += Table(("controller", *metrics), [
            (code(name), *(f"{m[f'{k}_mean']:.4g} ({m[f'{k}_median']:.4g})" for k in metrics))
            for name, m in rows.items()]).markdown()
    budget = {n: m["over_budget_step_fraction"] for n, m in rows.items()
              if m.get("over_budget_step_fraction")}
    if budget:
        lines += ["", "Steps whose QP stopped at the iteration budget (counted as failed "
                  "steps): " + ", ".join(f"`{n}` {100 * f:.2f} %" for n, f in budget.items())
                  + "."]
    order = sorted(rows, key=lambda n: (-rows[n]["success_rate"], rows[n]["cost_mean"]))
    lines += ["", "Ranking by success rate (then cost): "
              + " > ".join(f"`{n}` ({_pct(rows[n]['success_rate'])} %)" for n in order) + ".",
              ""]
    checks = [c for c in payload.get("checks", []) if c["section"] == key]
    if checks:
        lines += ["Checks:", "", *render_checks(checks), ""]
    return lines


def _timing(payload: dict) -> list[str]:
    t = payload["timing"]
    jobs = ", ".join(f"`{k}` {v:.0f} s" for k, v in t["jobs_s"].items())
    return [
        "## Timing", "",
        f"Total {t['total_s']:.0f} s ({t['total_s'] / 60:.1f} min): data "
        f"{t['data_s']:.0f} s, training and closed loops {t['pool_s']:.0f} s in "
        f"{t['executor']}, evaluation {t['evaluation_s']:.0f} s, figures and report "
        f"{t['report_s']:.0f} s. Per job (wall time in its process): {jobs}.", "",
        f"CPU time of all processes {t['cpu_s']:.0f} s on {t['cpu_count']} cores; load "
        "average at the end (1, 5, 15 min): "
        + ", ".join(f"{v:.1f}" for v in t["load_average_1_5_15"])
        + ". A load above the core count means other jobs shared the machine and stretched "
        "the wall times.", ""]


def _environment(payload: dict) -> list[str]:
    env = payload["environment"]
    packages = ", ".join(f"{k} {v}" for k, v in env["packages"].items() if v)
    return ["## Environment", "", f"Python {env['python']} on {env['platform']}; {packages}.",
            ""]


def render_report(system: System, payload: dict, out: Path) -> str:
    """The whole report; ``payload`` is the finished results.json content."""
    lines = _header(system, payload)
    paper = f" (paper: {system.paper_title})" if system.paper_title else ""
    table = prediction_table(payload["prediction"], system.paper or None,
                             reference=system.reference)
    lines += [f"## Prediction error{paper}", "", table, ""]
    checks = [c for c in payload.get("checks", []) if c["section"] == "prediction"]
    if checks:
        lines += ["## Checks of the paper's claims", "", *render_checks(checks), ""]
    lines += _ordering(system, payload) + _training(system, payload)
    for task in system.tasks:
        lines += _closed_loop(task, system.results_key(task.name), payload)
    for section in system.sections:
        if payload.get(section.key) is not None:
            lines += [f"## {section.title}", "", *section.render(payload[section.key], payload),
                      ""]
    if system.docs:
        lines += ["## Why our numbers differ from the paper's", "",
                  f"The decisions behind these numbers and every known difference from the "
                  f"paper's setup, with the evidence, are in `{system.docs}` of the hypermpc "
                  "repository.", ""]
    notes = [f"`{n}`: {t['status']}" for n, t in payload["training"].items()
             if t["status"] != "completed"]
    notes += [f"`{n}` never improved on its initial weights on validation (best "
              f"{fmt(t['best_val_error'])}, initial {fmt(t['initial_val_error'])}); its "
              "selected epoch is the best of the trained ones" for n, t in
              payload["training"].items() if t.get("improved") is False]
    notes += [f"job `{n}`: {e}" for n, e in payload.get("failed_jobs", {}).items()]
    if notes:
        lines += ["## Training notes", "", *[f"- {n}" for n in notes], ""]
    lines += ["## Figures", "", *[f"![{Path(p).stem}]({p})" for p in payload["figures"]], ""]
    lines += _timing(payload) + _environment(payload) + ["Raw numbers: `results.json`.", ""]
    return "\n".join(lines)


def _across(row: dict, spec: str = ".4g", scale: float = 1.0) -> list[str]:
    """``mean ± std (n)`` and the per-seed values of one ``seeds_payload`` statistic."""
    def one(v):
        return "—" if v is None else format(scale * v, spec)
    mean = ("—" if row["mean"] is None else
            f"{one(row['mean'])} ± {one(row['std'])}" + (f" ({row['n']})" if row["n"] < len(
                row["per_seed"]) else ""))
    return [mean, *(one(v) for v in row["per_seed"].values())]


def render_seeds_report(system: System, summary: dict) -> str:
    """``report.md`` of a ``--seeds`` run: mean ± std across seeds beside each seed's value
    (each seed's full report is in its own folder)."""
    seeds = summary["seeds"]
    cols = [f"seed {s}" for s in seeds]
    lines = [f"# {system.title} ({summary['preset']} preset), seeds "
             f"{', '.join(map(str, seeds))}", "",
             f"Every predictor trained and every controller run once per seed on the same data "
             f"(generated or split with seed {summary['data_seed']}); each seed's own report, "
             "results and figures are in its folder (" + ", ".join(
                 f"`{f}/`" for f in summary["folders"].values()) + "). Mean ± std across "
             "seeds (population std; a count in brackets where a seed lacks the value).", "",
             "## Prediction error (test split)", "",
             *Table(("model", "mean ± std", *cols, "paper"), [
                 (code(name), *_across(row["error_mean"]),
                  fmt(system.paper.get(name, {}).get("error")))
                 for name, row in summary["prediction"].items()]).markdown(), ""]
    for task in system.tasks:
        key = system.results_key(task.name)
        if not summary.get(key):
            continue
        table = Table(("controller", "cost: mean ± std", *cols, "success [%]: mean ± std",
                       *cols), [(code(name), *_across(row["cost_mean"], ".2f"),
                                 *_across(row["success_rate"], ".0f", 100.0))
                                for name, row in summary[key].items()])
        lines += [f"## {task.title}", "", *table.markdown(), ""]
    for extra in system.sections:  # a system's tabular sections: each number's mean ± std
        rows = summary.get(extra.key)
        if not rows:
            continue
        fields = list(dict.fromkeys(f for r in rows.values() for f in r))
        table = Table(("row", *map(code, fields)), [
            (code(name), *(_across(r[f])[0] if f in r else "—" for f in fields))
            for name, r in rows.items()])
        lines += [f"## {extra.title}", "", "Mean ± std across seeds.", "", *table.markdown(),
                  ""]
    if summary["checks"]:
        verdict = {True: "met", False: "**not met**", None: "—"}
        table = Table(("check", *cols), [(c["label"], *(verdict[m] for m in c["met"].values()))
                                         for c in summary["checks"]])
        lines += ["## Checks of the paper's claims, per seed", "", *table.markdown(), ""]
    if summary.get("failed_jobs"):
        lines += ["## Failed jobs", "", *[f"- `{n}`: {e}" for n, e in
                                          summary["failed_jobs"].items()], ""]
    t = summary["timing"]
    lines += ["## Timing", "", f"Total {t['total_s']:.0f} s: data {t['data_s']:.0f} s, every "
              f"seed's training and closed loops {t['pool_s']:.0f} s on {t['executor']}.", ""]
    lines += _environment(summary) + ["Raw numbers: `results.json`.", ""]
    return "\n".join(lines)
