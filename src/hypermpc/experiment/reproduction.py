"""``hypermpc reproduce SYSTEM``: one pipeline for every system.

data → train every predictor of the preset (and the oracles' base models) → every
closed-loop task with every controller → evaluate → the system's sections → figures →
``results.json`` (strict JSON, written once, atomically) and ``report.md``.

Training and closed-loop episodes are jobs of one :class:`~hypermpc.experiment.jobs.JobPool`:
a controller's episodes start as soon as its predictor is trained. The job graph is
:mod:`.job_graph`, the jobs :mod:`.job_functions`, the payload :mod:`.assembly`; this
module drives them and writes the files.
"""

from __future__ import annotations

import time
from pathlib import Path

from hypermpc._env import environment
from hypermpc._io import LOCK_FILE, FolderLock, atomic_write_json, atomic_write_text
from hypermpc.data import DataError
from hypermpc.data.folder import generated_dataset
from hypermpc.errors import ConfigError
from hypermpc.experiment.assembly import Context, assemble, timing
from hypermpc.experiment.executors import Executor
from hypermpc.experiment.job_functions import (  # re-exported: the studies build on them
    ControlJob,
    GenerateJob,
    TrainJob,
    control_job,
    generate_job,
    make_task,
    train_job,
)
from hypermpc.experiment.job_graph import experiment_jobs
from hypermpc.experiment.jobs import JobPool, default_workers
from hypermpc.experiment.pipeline import RunExists, load_system_data
from hypermpc.experiment.report import render_report, render_seeds_report, training_status
from hypermpc.experiment.seeds import prefixed, seeds_payload
from hypermpc.experiment.system import Preset, System

__all__ = ["reproduce", "Context", "resolve_data", "make_task", "train_job",
           "control_job", "generate_job", "TrainJob", "ControlJob", "GenerateJob"]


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
        ConfigError: a seed appears twice in ``seeds``.
    """
    t_start = time.perf_counter()
    out = Path(out)
    preset = system.preset(preset_name)
    if seeds is not None and len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {','.join(map(str, seeds))}: a seed appears twice")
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
            jobs += prefixed(experiment_jobs(system, preset, folder, data_path, s, reuse_runs,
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
            payload = assemble(system, preset, folder, data_path, dataset, split, s, mine, log)
            payload["timing"] = timing(mine, where, t_start, t_data, t_pool,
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
                f"({outcome.seconds:.0f} s, {training_status(r)})")
        else:
            s = r["summary"]
            log(f"  {name}: cost {s['cost_mean']:.2f} ± {s['cost_std']:.2f}, success "
                f"{100 * s['success_rate']:.0f} %, solver failures in "
                f"{100 * s['solver_failure_rate']:.0f} % of episodes, solve "
                f"{s['solve_ms_median']:.2f} ms (p95 {s['solve_ms_p95']:.2f}), inference "
                f"{s['inference_ms_median']:.3f} ms, {100 * s['over_period_step_fraction']:.1f}"
                f" % of steps over the period ({outcome.seconds:.0f} s)")
    return report
