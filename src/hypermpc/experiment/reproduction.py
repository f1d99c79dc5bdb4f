"""``hypermpc reproduce SYSTEM``: one pipeline for every system.

data → train every predictor of the preset (and the oracles' base models) → every
closed-loop task with every controller → evaluate → the system's sections → figures →
``results.json`` (strict JSON, written once, atomically) and ``report.md``.

Training and closed-loop episodes are jobs of one :class:`~hypermpc.experiment.jobs.JobPool`:
a controller's episodes start as soon as its predictor is trained.
"""

from __future__ import annotations

import os
import resource
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from hypermpc._env import environment
from hypermpc._io import LOCK_FILE, FolderLock, atomic_write_json, atomic_write_text
from hypermpc.data import DataError, Dataset
from hypermpc.data.folder import generated_dataset
from hypermpc.evaluation.figures import plot_learning_curves
from hypermpc.evaluation.metrics import paired_win_rate
from hypermpc.evaluation.report import prediction_section
from hypermpc.experiment.checks import evaluate_checks
from hypermpc.experiment.executors import Executor
from hypermpc.experiment.figures import closed_loop_figures
from hypermpc.experiment.jobs import Job, JobPool, default_workers
from hypermpc.experiment.pipeline import (
    RunExists,
    evaluate_runs,
    load_system_data,
    train_run,
)
from hypermpc.experiment.registry import get_system
from hypermpc.experiment.report import render_report, render_seeds_report
from hypermpc.experiment.seeds import prefixed, seeds_payload
from hypermpc.experiment.system import Preset, System
from hypermpc.mpc.closed_loop import episode_record, run_controller
from hypermpc.training.checkpoint import RunHistory
from hypermpc.training.trainer import TrainingDiverged

__all__ = ["reproduce", "Context", "resolve_data", "make_task", "train_job",
           "control_job", "generate_job"]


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


# --- jobs (module-level: they run in worker processes; studies build on them too) --------

def train_job(system_ref: str, name: str, spec_name: str, data_path: str, run_dir: str,
               preset_name: str, seed: int, init_run: str | None, reuse: bool,
               verbose: bool, override: dict | None = None) -> dict:
    system = get_system(system_ref)
    spec = system.preset(preset_name).spec(spec_name)

    def on_epoch(r: dict) -> None:
        print(f"  [{name}] epoch {r['epoch'] + 1}/{r['epochs']}: train loss "
              f"{r['train_loss']:.4g}, val error {r['val_error']:.4g} (best "
              f"{r['best_val_error']:.4g}), {r['elapsed_s']:.0f} s", file=sys.stderr,
              flush=True)

    try:
        outcome = train_run(system, spec_name, data_path, run_dir, preset_name=preset_name,
                            seed=seed, init_run=init_run, reuse=reuse, overwrite=True,
                            on_epoch=on_epoch if verbose else None, override=override)
        status = "completed (reused)" if outcome.reused else outcome.status
        best, epoch = outcome.best_val_error, outcome.best_epoch
    except TrainingDiverged as exc:
        status, best, epoch = "diverged", exc.result.best_val_error, exc.result.best_epoch
    return {"best_val_error": best, "best_epoch": epoch, "status": status, "mode": spec.mode,
            "batch_size": spec.batch_size}


def generate_job(system_ref: str, out_dir: str, n_episodes: int, seed: int,
                  options: dict, overwrite: bool) -> str:
    generated_dataset(out_dir, get_system(system_ref).data.generate, n_episodes, seed,
                      options, overwrite=overwrite)
    return out_dir


def control_job(system_ref: str, task_name: str, preset_name: str, controller: str,
                 run_dir: str, oracle: str | None, data_path: str,
                 overrides: dict | None = None) -> dict:
    system = get_system(system_ref)
    decl = system.task(task_name)
    settings = replace(decl.settings_for(preset_name), **(overrides or {}))
    return run_controller(make_task(system, decl, settings, data_path), run_dir, oracle=oracle,
                          name=controller)


def make_task(system: System, decl, settings, data_path=None):
    """The task of ``decl`` with ``settings``; a task that needs data gets the test split."""
    if not decl.needs_data:
        return decl.task(settings)
    if data_path is None:
        raise DataError(f"task {decl.name!r} takes its episodes from the data; pass --data")
    preset = next(iter(system.presets.values()))
    dataset, split = load_system_data(system, data_path, preset)
    return decl.task(settings, dataset.subset(split["test"]))


# --- the pipeline ------------------------------------------------------------------------

def resolve_data(system: System, preset: Preset, out: Path, data_path, seed: int, log,
                 overwrite: bool = False) -> Path:
    """The data to use: given, generated into ``out/data`` (kept when it was generated with
    the same episodes and seed), or the system's default."""
    if data_path is not None:
        path = Path(data_path)
        if not path.exists():
            raise DataError(f"--data {path}: no such file or folder")
        return path
    if system.data.generate is not None:
        log(f"data: {preset.n_episodes} episodes, seed {seed} -> {out / 'data'}")
        t0 = time.perf_counter()
        path, generated = generated_dataset(out / "data", system.data.generate,
                                            preset.n_episodes, seed, {}, overwrite=overwrite)
        log(f"  {'generated' if generated else 'kept the same earlier dataset'} in "
            f"{time.perf_counter() - t0:.1f} s")
        return path
    found = system.data.default_path() if system.data.default_path else None
    if found is None:
        raise DataError(f"system {system.name!r} has no generator and no default data; pass "
                        f"--data ({system.data.help})")
    return Path(found)


def _train_cost(preset: Preset, name: str) -> float:
    """A rough run time of training ``name`` (s on a laptop core), only to order the jobs."""
    config, spec = preset.train_config(name), preset.spec(name)
    steps = config.epochs * (config.steps_per_epoch or 20)
    per_step = 0.005 if spec.mode == "single" else 0.03
    # the residual network is evaluated inside every RK4 stage of the rollout
    return steps * per_step * (2.0 if spec.kind == "residual" else 1.0)


def _control_cost(settings) -> float:
    """A rough run time of one controller's episodes (s), only to order the jobs."""
    steps = getattr(settings, "episode_s", 10.0) / getattr(settings, "dt", 0.01)
    nodes = getattr(settings, "coarse_nodes", None) or getattr(settings, "n_nodes", 100)
    return 3.5e-5 * getattr(settings, "n_episodes", 10) * steps * nodes


def _jobs(system: System, preset: Preset, out: Path, data_path: Path, seed: int,
          reuse: bool, overwrite: bool, verbose: bool) -> list[Job]:
    runs = out / "runs"
    ref, pname = system.ref, preset.name
    jobs = []
    for spec in preset.predictors:
        init = str(runs / spec.init_from) if spec.init_from else None
        jobs.append(Job(f"train:{spec.name}", train_job,
                        (ref, spec.name, spec.name, str(data_path), str(runs / spec.name),
                         pname, seed, init, reuse, verbose),
                        after=(f"train:{spec.init_from}",) if spec.init_from else (),
                        cost=_train_cost(preset, spec.name)))
    for decl in system.tasks:
        cost = _control_cost(decl.settings_for(pname))
        for controller in decl.controllers:
            oracle = decl.oracle(controller)
            if oracle is None:
                base, after, run_dir = controller, f"train:{controller}", runs / controller
            elif oracle.data is None:
                base, after, run_dir = oracle.base, f"train:{oracle.base}", runs / oracle.base
            else:
                base, after = oracle.base, f"train:{oracle.name}_base"
                run_dir = runs / f"{oracle.name}_base"
                data = out / f"data_{oracle.name}"
                episodes = oracle.episodes.get(pname, preset.n_episodes)
                jobs.append(Job(f"data:{oracle.name}", generate_job,
                                (ref, str(data), episodes, seed + 1, dict(oracle.data),
                                 overwrite), cost=0.6 * episodes))
                jobs.append(Job(after, train_job,
                                (ref, f"{oracle.name}_base", base, str(data), str(run_dir),
                                 pname, seed, None, reuse, verbose),
                                after=(f"data:{oracle.name}",), cost=_train_cost(preset, base)))
            if base not in preset.names:
                continue
            jobs.append(Job(f"control:{decl.name}:{controller}", control_job,
                            (ref, decl.name, pname, controller, str(run_dir),
                             None if oracle is None else oracle.name, str(data_path)),
                            after=(after,), cost=cost))
    return jobs


def _check_out(out: Path, reuse: bool, overwrite: bool) -> None:
    entries = [p for p in out.iterdir() if p.name != LOCK_FILE] if out.exists() else []
    if entries and not (reuse or overwrite) and ((out / "runs").exists()
                                                 or (out / "results.json").exists()):
        raise RunExists(f"{out} already holds an experiment; pass --reuse-runs to keep its "
                        "completed runs or --overwrite to train everything again")


def reproduce(system: System, preset_name: str, out: str | Path, *, data_path=None,
              seed: int = 0, seeds: list[int] | None = None, workers: int | None = None,
              executor: Executor | None = None, reuse_runs: bool = False,
              overwrite: bool = False, log=print, verbose: bool = True) -> dict:
    """Run the system's whole experiment and write ``results.json``, ``report.md``, figures.

    Args:
        system: the declaration.
        preset_name: one of its presets.
        out: output folder (``data/``, ``runs/<name>/``, ``figures/``, the two files).
        data_path: the data (default: generated into ``out/data`` for a simulated system,
            else the system's default data).
        seed: seed of data generation and (without ``seeds``) of training.
        seeds: training seeds: every predictor and closed loop once per seed, each seed's
            experiment in ``out/seed_<s>/`` (all on the data of ``seed``), and in ``out`` the
            mean ± std across seeds beside the per-seed numbers (:func:`seeds_payload`).
        workers: processes of the job pool (default :func:`default_workers`).
        executor: where the jobs run instead (e.g. Ray); closed at the end.
        reuse_runs: keep completed runs with the same configuration and data.
        overwrite: train everything again in a folder that holds an experiment.
        log: one-line status printer.
        verbose: print a line per epoch and finished job.

    Returns:
        The ``results.json`` payload (of ``out``: the seeds' summary when ``seeds`` is given).

    Raises:
        DataError: the data cannot be found or loaded.
        RunExists: ``out`` holds an experiment and neither ``reuse_runs`` nor ``overwrite``.
    """
    t_start = time.perf_counter()
    out = Path(out)
    preset = system.preset(preset_name)
    if seeds is not None and len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {','.join(map(str, seeds))}: a seed appears twice")
    folders = ({seed: out} if seeds is None else {s: out / f"seed_{s}" for s in seeds})
    with FolderLock(out, "experiment folder"):
        for folder in {out, *folders.values()}:
            _check_out(folder, reuse_runs, overwrite)
        data_path = resolve_data(system, preset, out, data_path, seed, log, overwrite)
        dataset, split = load_system_data(system, data_path, preset)
        t_data = time.perf_counter()
        jobs = []
        for s, folder in folders.items():
            prefix = "" if seeds is None else f"seed_{s}/"
            jobs += prefixed(_jobs(system, preset, folder, data_path, s, reuse_runs,
                                    overwrite, verbose), prefix)
        with JobPool(default_workers() if workers is None else workers, log,
                     executor) as pool:
            log(f"{system.name}: {len(preset.predictors)} predictors"
                + "".join(f", task {t.name} with {len(t.controllers)} controllers"
                          for t in system.tasks)
                + ("" if seeds is None else f", seeds {', '.join(map(str, seeds))}")
                + f"; jobs on {pool.describe()}")
            outcomes = pool.run(jobs, on_done=_reporter(log))
            where = pool.describe()
        t_pool = time.perf_counter()
        payloads = {}
        for s, folder in folders.items():
            prefix = "" if seeds is None else f"seed_{s}/"
            mine = {n[len(prefix):]: o for n, o in outcomes.items() if n.startswith(prefix)}
            payload = _assemble(system, preset, folder, data_path, dataset, split, s, mine,
                                log)
            payload["timing"] = _timing(mine, where, t_start, t_data, t_pool,
                                        payload.pop("_evaluation_s"))
            payload["environment"] = environment()
            atomic_write_text(folder / "report.md", render_report(system, payload, folder))
            atomic_write_json(folder / "results.json", payload)
            payloads[s] = payload
        if seeds is None:
            log(f"wrote {out / 'results.json'} and {out / 'report.md'}")
            return payloads[seed]
        summary = seeds_payload(system, preset, payloads, seed)
        summary["timing"] = {"total_s": time.perf_counter() - t_start,
                             "data_s": t_data - t_start, "pool_s": t_pool - t_data,
                             "executor": where}
        summary["environment"] = environment()
        atomic_write_text(out / "report.md", render_seeds_report(system, summary))
        atomic_write_json(out / "results.json", summary)
    log(f"wrote {out / 'results.json'} and {out / 'report.md'} (and one folder per seed)")
    return summary


def _reporter(log):
    def report(outcome) -> None:
        prefix, _, job = outcome.name.rpartition("/")  # a seed's jobs: seed_S/kind:name
        kind, _, name = job.partition(":")
        name = f"{prefix}/{name}" if prefix else name
        if not outcome.ok or kind == "data":
            return
        r = outcome.result
        if kind == "train":
            log(f"  {name} ({r['mode']}, batch {r['batch_size']}): best validation error "
                f"{r['best_val_error']:.4g} at epoch {r['best_epoch']} "
                f"({outcome.seconds:.0f} s, {r['status']})")
        else:
            s = r["summary"]
            log(f"  {name}: cost {s['cost_mean']:.2f} ± {s['cost_std']:.2f}, success "
                f"{100 * s['success_rate']:.0f} %, solver failures in "
                f"{100 * s['solver_failure_rate']:.0f} % of episodes, solve "
                f"{s['solve_ms_median']:.2f} ms (p95 {s['solve_ms_p95']:.2f}), inference "
                f"{s['inference_ms_median']:.3f} ms, {100 * s['over_period_step_fraction']:.1f}"
                f" % of steps over the period ({outcome.seconds:.0f} s)")
    return report


def _assemble(system: System, preset: Preset, out: Path, data_path: Path, dataset: Dataset,
              split: dict, seed: int, outcomes: dict, log) -> dict:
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
    payload["paired"] = ({n: paired_win_rate(table["hyperpm"]["errors"], r["errors"])
                          for n, r in table.items() if n != "hyperpm"}
                         if "hyperpm" in table else {})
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


def _public(value):
    """``value`` without the dict keys that start with ``_`` (figure data, not results)."""
    if isinstance(value, dict):
        return {k: _public(v) for k, v in value.items() if not str(k).startswith("_")}
    return value


def _figures(ctx: Context, histories: dict, names: list[str]) -> list[Path]:
    figures = list(ctx.system.figures(ctx)) if ctx.system.figures and ctx.evaluations else []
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
            "seconds": outcome.seconds, "status": r["status"], "mode": r["mode"],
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


def _timing(outcomes: dict, where: str, t_start: float, t_data: float, t_pool: float,
            evaluation_s: float) -> dict:
    usage = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    now = time.perf_counter()
    return {"total_s": now - t_start, "data_s": t_data - t_start, "pool_s": t_pool - t_data,
            "evaluation_s": evaluation_s, "report_s": now - t_pool - evaluation_s,
            "executor": where, "jobs_s": {n: o.seconds for n, o in outcomes.items() if o.ok},
            "cpu_s": sum(u.ru_utime + u.ru_stime for u in usage),
            "cpu_count": os.cpu_count(), "load_average_1_5_15": list(os.getloadavg())}

