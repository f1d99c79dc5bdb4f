"""Results assembly: from the finished jobs of one experiment to its ``results.json``
payload — evaluation on the test split, the closed-loop summaries, the paired comparison,
the system's sections and every figure.
"""

from __future__ import annotations

import os
import resource
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from hypermpc.data import Dataset
from hypermpc.evaluation.figures import plot_learning_curves
from hypermpc.evaluation.metrics import paired_win_rate
from hypermpc.evaluation.report import prediction_section
from hypermpc.experiment.checks import evaluate_checks
from hypermpc.experiment.figures import closed_loop_figures, prediction_figures
from hypermpc.experiment.job_functions import make_task
from hypermpc.experiment.pipeline import evaluate_runs
from hypermpc.experiment.system import Preset, System
from hypermpc.mpc.closed_loop import episode_record
from hypermpc.training.checkpoint import RunHistory

__all__ = ["Context", "assemble", "timing"]


@dataclass
class Context:
    """What a system's sections and figures may read about the finished experiment.

    Attributes:
        system, preset: the declaration and the preset run.
        out: the output folder; ``fig_dir`` its figures folder.
        data_path, dataset, split: the data and its split by episode.
        evaluations: row name -> the test-split evaluation (see
            :func:`~hypermpc.experiment.pipeline.evaluate_runs`), every trained predictor.
        histories: run name -> :class:`~hypermpc.training.checkpoint.RunHistory`.
        closed_loop: task name -> controller -> ``run_controller`` result.
        payload: the results so far.
    """

    system: System
    preset: Preset
    out: Path
    data_path: Path
    dataset: Dataset
    split: dict[str, list[str]]
    evaluations: dict[str, dict]
    histories: dict[str, RunHistory]
    closed_loop: dict[str, dict] = field(default_factory=dict)
    payload: dict = field(default_factory=dict)

    @property
    def fig_dir(self) -> Path:
        return self.out / "figures"

    @property
    def runs_dir(self) -> Path:
        return self.out / "runs"

    def evaluate(self, names, split: str) -> dict[str, dict]:
        """Evaluate trained runs on another split."""
        return evaluate_runs(self.data_path, [self.runs_dir / n for n in names], split=split)


def assemble(system: System, preset: Preset, out: Path, data_path: Path, dataset: Dataset,
             split: dict, seed: int, outcomes: dict, log) -> dict:
    """The ``results.json`` payload of one experiment in ``out`` from its job outcomes
    (job name -> :class:`~hypermpc.experiment.jobs.JobOutcome`), figures drawn; the
    evaluation's wall time is under ``_evaluation_s`` for :func:`timing`."""
    runs = out / "runs"
    trained = {n.partition(":")[2]: o for n, o in outcomes.items()
               if n.startswith("train:") and o.ok and (runs / n.partition(":")[2]
                                                        / "best.eqx").exists()}
    names = [n for n in preset.names if n in trained]
    histories = {n: RunHistory.read(runs / n) for n in trained}
    log("evaluating on the test split ...")
    t0 = time.perf_counter()
    evaluations = evaluate_runs(data_path, [runs / n for n in names]) if names else {}
    evaluation_s = time.perf_counter() - t0
    table = {n: evaluations[n] for n in system.table if n in evaluations}
    ctx = Context(system, preset, out, Path(data_path), dataset, split, evaluations,
                  histories)
    payload = {"system": system.name, "preset": preset.name,
               "prediction": prediction_section({n: r["metrics"] for n, r in table.items()})}
    for decl in system.tasks:
        results = {c: outcomes[f"control:{decl.name}:{c}"].result for c in decl.controllers
                   if outcomes.get(f"control:{decl.name}:{c}") is not None
                   and outcomes[f"control:{decl.name}:{c}"].ok}
        ctx.closed_loop[decl.name] = results
        if not results:
            continue
        key = system.results_key(decl.name)
        payload[key] = {c: r["summary"] for c, r in results.items()}
        payload[f"{key}_settings"] = asdict(decl.settings_for(preset.name))
        payload[f"{key}_episodes"] = {c: [episode_record(e) for e in r["episodes"]]
                                      for c, r in results.items()}
    payload["training"] = {n: _training_summary(trained[n], histories[n]) for n in trained}
    payload["validation_error"] = {n: trained[n].result["best_val_error"] for n in names}
    payload["paired"] = _paired(table, system.proposed)
    payload["settings"] = _settings(preset, data_path, dataset, split, seed, table, trained)
    failed = {n: o.error for n, o in outcomes.items() if not o.ok}
    if failed:
        payload["failed_jobs"] = failed
    ctx.payload = payload
    figures = _figures(ctx, histories, names)
    for section in system.sections:
        computed = section.compute(ctx)
        if computed is None:
            continue
        payload[section.key] = _public(computed)
        if section.figures is not None:
            figures += section.figures(ctx, computed)
    payload["checks"] = evaluate_checks(system.checks, payload) + [
        c for decl in system.tasks for c in evaluate_checks(
            [replace(k, section=system.results_key(decl.name)) for k in decl.checks], payload)]
    payload["figures"] = [str(Path(p).relative_to(out)) for p in figures]
    payload["_evaluation_s"] = evaluation_s
    return payload


def _paired(table: dict, proposed: str | None) -> dict:
    """Per table model, the fraction of test windows where ``proposed``'s error is lower."""
    if proposed not in table:
        return {}
    return {n: paired_win_rate(table[proposed]["errors"], r["errors"])
            for n, r in table.items() if n != proposed}


def _public(value):
    """``value`` without the dict keys that start with ``_`` (figure data, not results)."""
    if isinstance(value, dict):
        return {k: _public(v) for k, v in value.items() if not str(k).startswith("_")}
    return value


def _figures(ctx: Context, histories: dict, names: list[str]) -> list[Path]:
    figures = []
    if ctx.evaluations:
        if ctx.system.prediction_figures is not None:
            figures += prediction_figures(ctx, ctx.system.prediction_figures)
        if ctx.system.figures is not None:
            figures += ctx.system.figures(ctx)
    table = [n for n in ctx.system.table if n in names]
    if table:
        figures.append(plot_learning_curves(
            ctx.fig_dir / "learning_curves.png", {n: histories[n].history for n in table},
            title="Learning curves (validation error: model selection)"))
    for decl in ctx.system.tasks:
        if decl.figure is not None and ctx.closed_loop.get(decl.name):
            task = make_task(ctx.system, decl, decl.settings_for(ctx.preset.name),
                             ctx.data_path)
            figures += closed_loop_figures(ctx.fig_dir, decl, task, ctx.closed_loop[decl.name])
    return figures


def _training_summary(outcome, history: RunHistory) -> dict:
    r, records = outcome.result, history.history
    return {"best_val_error": r["best_val_error"], "best_epoch": history.best_epoch,
            "epochs_run": len(records),
            "final_train_loss": records[-1]["train_loss"] if records else None,
            "final_val_error": records[-1]["val_error"] if records else None,
            "initial_val_error": history.initial_val_error, "improved": history.improved,
            "seconds": outcome.seconds, "status": r["status"], "reused": r["reused"],
            "mode": r["mode"],
            "batch_size": r["batch_size"]}


def _settings(preset: Preset, data_path, dataset: Dataset, split: dict, seed: int,
              table: dict, trained: dict) -> dict:
    dt = dataset.schema.sample_time
    windows = next(iter(table.values()))["windows"] if table else None
    return {"data": str(data_path), "history": preset.history, "horizon": preset.horizon,
            "strides": {s: preset.stride(s) for s in ("train", "val", "test")},
            "sample_time": dt, "n_episodes": len(dataset), "split_seed": preset.split_seed,
            "split": split, "seed": seed,
            "minutes": {k: sum(len(e) for e in dataset.subset(v)) * dt / 60
                        for k, v in split.items()},
            "epochs": {n: preset.train_config(n).epochs for n in preset.names if n in trained},
            "n_windows_test": 0 if windows is None else len(windows)}


def timing(outcomes: dict, where: str, t_start: float, t_data: float, t_pool: float,
           evaluation_s: float) -> dict:
    """Wall times of the experiment's phases and jobs, CPU time and the machine's load."""
    usage = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    now = time.perf_counter()
    return {"total_s": now - t_start, "data_s": t_data - t_start, "pool_s": t_pool - t_data,
            "evaluation_s": evaluation_s, "report_s": now - t_pool - evaluation_s,
            "executor": where, "jobs_s": {n: o.seconds for n, o in outcomes.items() if o.ok},
            "cpu_s": sum(u.ru_utime + u.ru_stime for u in usage),
            "cpu_count": os.cpu_count(), "load_average_1_5_15": list(os.getloadavg())}

