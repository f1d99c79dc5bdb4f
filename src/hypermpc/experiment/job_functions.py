"""The engine's job functions and their arguments: train a predictor, generate a dataset,
run a controller's episodes.

Each function takes one small frozen dataclass that names everything the job needs by
reference (the system's reference, paths, names), so a worker process or a Ray task
resolves the rest itself; ``reproduce``, ``sweep`` and the studies build their jobs from
these.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hypermpc._io import atomic_write_json
from hypermpc.data import DataError, FutureControls
from hypermpc.data.folder import generated_dataset
from hypermpc.experiment.logged_data import SUMMARY_FILE, save_closed_loop_data
from hypermpc.experiment.pipeline import load_system_data, train_run
from hypermpc.experiment.registry import get_system
from hypermpc.experiment.system import ClosedLoop, System
from hypermpc.mpc.closed_loop import run_controller
from hypermpc.training.checkpoint import RunStatus
from hypermpc.training.run_config import RunConfig
from hypermpc.training.trainer import TrainingDiverged

__all__ = ["TrainJob", "GenerateJob", "ControlJob", "train_job", "generate_job",
           "control_job", "make_task"]


@dataclass(frozen=True)
class TrainJob:
    """Train one predictor of a preset into a run directory (:func:`train_job`).

    Attributes:
        system: the system's reference (:attr:`~hypermpc.experiment.System.ref`).
        name: the run's name in the log.
        spec: the preset's predictor trained.
        data: the data (a dataset folder, schema or log file).
        run_dir: the run directory written.
        preset: the preset.
        seed: the training seed.
        init_run: the run whose trained θ initialises it (None: the model's nominal θ).
        reuse: keep a completed run of the same configuration and data.
        verbose: print a line per epoch.
        override: settings this run changes (a sweep's value), None: none.
        epochs: the run's epochs instead of the preset's (None: the preset's).
        split_file: the episodes of each split as a JSON file (None: the system's split).
        weights_from: a trained run of the same predictor to fine-tune (None: fresh).
        future: the controls the training windows' horizon holds (applied or planned).
    """

    system: str
    name: str
    spec: str
    data: str
    run_dir: str
    preset: str
    seed: int
    init_run: str | None = None
    reuse: bool = False
    verbose: bool = False
    override: Mapping[str, Any] | None = None
    epochs: int | None = None
    split_file: str | None = None
    weights_from: str | None = None
    future: FutureControls = FutureControls.APPLIED


@dataclass(frozen=True)
class GenerateJob:
    """Generate a simulated system's dataset (:func:`generate_job`).

    Attributes:
        system: the system's reference.
        out_dir: the dataset folder.
        n_episodes, seed: episodes and seed of the generator.
        options: keywords of the system's generator (e.g. ``{"backlash": False}``).
        overwrite: replace a dataset generated with other settings.
    """

    system: str
    out_dir: str
    n_episodes: int
    seed: int
    options: Mapping[str, Any]
    overwrite: bool = False


@dataclass(frozen=True)
class ControlJob:
    """Run one controller's episodes of a closed-loop task (:func:`control_job`).

    Attributes:
        system: the system's reference.
        task: the task's name.
        preset: the preset whose task settings are used.
        controller: the controller's name in the results.
        run_dir: the trained run that predicts its θ.
        oracle: the task's oracle this controller is, None: the run's predictor.
        data: the data of a task that takes its episodes from data.
        overrides: task settings this job changes (e.g. the plant's rope length).
        log_data: a folder the episodes are saved to as a dataset of the run's predictor
            model (:func:`hypermpc.experiment.control.save_closed_loop_data`); None: none.
        split: the split whose episodes a task that takes them from data gets.
    """

    system: str
    task: str
    preset: str
    controller: str
    run_dir: str
    oracle: str | None = None
    data: str | None = None
    overrides: Mapping[str, Any] | None = None
    log_data: str | None = None
    split: str = "test"


def train_job(job: TrainJob) -> dict:
    """Train ``job``'s predictor; returns its best validation error, epoch and status."""
    system = get_system(job.system)
    spec = system.preset(job.preset).spec(job.spec)
    name = job.name

    def on_epoch(r: dict) -> None:
        print(f"  [{name}] epoch {r['epoch'] + 1}/{r['epochs']}: train loss "
              f"{r['train_loss']:.4g}, val error {r['val_error']:.4g} (best "
              f"{r['best_val_error']:.4g}), {r['elapsed_s']:.0f} s", file=sys.stderr,
              flush=True)

    try:
        outcome = train_run(system, job.spec, job.data, job.run_dir, preset_name=job.preset,
                            seed=job.seed, init_run=job.init_run, reuse=job.reuse,
                            overwrite=True, on_epoch=on_epoch if job.verbose else None,
                            override=None if job.override is None else dict(job.override),
                            epochs=job.epochs, split_file=job.split_file,
                            weights_from=job.weights_from, future=job.future)
        status, reused = RunStatus(outcome.status), outcome.reused
        best, epoch = outcome.best_val_error, outcome.best_epoch
    except TrainingDiverged as exc:
        status, reused = RunStatus.DIVERGED, False
        best, epoch = exc.result.best_val_error, exc.result.best_epoch
    return {"best_val_error": best, "best_epoch": epoch, "status": status, "reused": reused,
            "mode": spec.mode, "batch_size": spec.batch_size}


def generate_job(job: GenerateJob) -> str:
    """Generate ``job``'s dataset (kept when it was generated the same way); returns its
    folder."""
    generated_dataset(job.out_dir, get_system(job.system).data.generate, job.n_episodes,
                      job.seed, dict(job.options), overwrite=job.overwrite)
    return job.out_dir


def control_job(job: ControlJob) -> dict:
    """Run ``job``'s controller on its task; returns ``run_controller``'s result."""
    system = get_system(job.system)
    decl = system.task(job.task)
    settings = replace(decl.settings_for(job.preset), **(job.overrides or {}))
    task = make_task(system, decl, settings, job.data, job.split)
    result = run_controller(task, job.run_dir, oracle=job.oracle, name=job.controller,
                            keep_data=job.log_data is not None)
    if job.log_data is not None:
        save_closed_loop_data(Path(job.log_data), result["episodes"], task,
                              RunConfig.read(job.run_dir))
        atomic_write_json(Path(job.log_data) / SUMMARY_FILE, result["summary"])
    return result


def make_task(system: System, decl: ClosedLoop, settings, data_path=None, split: str = "test"):
    """The task of ``decl`` with ``settings``; a task that needs data gets the episodes of
    ``split`` (default the test split)."""
    if not decl.needs_data:
        return decl.task(settings)
    if data_path is None:
        raise DataError(f"task {decl.name!r} takes its episodes from the data; pass --data")
    preset = next(iter(system.presets.values()))
    dataset, episodes = load_system_data(system, data_path, preset)
    return decl.task(settings, dataset.subset(episodes[split]))
