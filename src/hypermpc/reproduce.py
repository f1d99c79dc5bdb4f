"""System-independent parts of ``hypermpc reproduce``: train every predictor of a preset.

Each system's ``reproduce`` (``hypermpc.systems.<name>.reproduce``) calls
:func:`train_predictors` and then writes its own report.
"""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

from hypermpc.evaluation.metrics import paired_win_rate
from hypermpc.pipeline import train_run
from hypermpc.predictors import PredictorSpec
from hypermpc.training.trainer import TrainingDiverged

__all__ = ["train_predictors", "paired_against", "default_workers"]


def default_workers() -> int:
    """One training process per CPU core, at most 2 (each XLA process keeps a core busy)."""
    return min(2, os.cpu_count() or 1)


def train_predictors(system, preset, data_path, runs_dir: str | Path, *, seed: int = 0,
                     workers: int | None = None, reuse_runs: bool = False,
                     progress_factory=None, log=print, names: list[str] | None = None,
                     preset_name: str | None = None) -> dict[str, dict]:
    """Train the preset's predictors into ``runs_dir/<name>``.

    The models without an initialiser (``const_l``, ``const_s``) train first in this
    process (with a progress bar); the others start from their ``init_from`` run and train in
    ``workers`` processes, longest first so the workers finish together.

    Args:
        system: the :class:`~hypermpc.systems.registry.SystemDef`.
        preset: its :class:`~hypermpc.systems.registry.ExperimentPreset`.
        data_path: dataset path understood by the system.
        runs_dir: parent folder of the run directories.
        seed: training seed.
        workers: training processes (default :func:`default_workers`).
        reuse_runs: keep run directories of an earlier call whose training completed with
            the same predictor spec, preset and seed.
        progress_factory: ``(description) -> progress(total)`` or None.
        log: one-line status printer.
        names: train only these predictors (default: all of the preset, in order).
        preset_name: registered preset name the workers look up (default ``preset.name``).

    Returns:
        ``name -> {"best_val_error", "best_epoch", "status", "seconds", "mode",
        "batch_size"}`` in the preset's order.
    """
    workers = default_workers() if workers is None else workers
    runs_dir = Path(runs_dir)
    preset_name = preset_name or preset.name
    order = names or [s.name for s in preset.predictors]
    first = [n for n in order if preset.spec(n).init_from is None]
    rest = sorted((n for n in order if n not in first), key=lambda n: -_cost(preset, n))
    outcomes = {}
    for n in first:
        outcomes[n] = _train_one(system.name, n, data_path, runs_dir, preset_name, seed,
                                 progress_factory, None, reuse_runs)
        log(_summary(n, outcomes[n]))
    n_workers = max(1, min(workers, len(rest)))
    if n_workers == 1:
        for n in rest:
            outcomes[n] = _train_one(system.name, n, data_path, runs_dir, preset_name, seed,
                                     progress_factory, None, reuse_runs)
            log(_summary(n, outcomes[n]))
    elif rest:
        log(f"training {', '.join(rest)} in {n_workers} processes ...")
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(n_workers, mp_context=context) as pool:
            futures = {pool.submit(_train_one, system.name, n, data_path, runs_dir,
                                   preset_name, seed, None, True, reuse_runs): n
                       for n in rest}
            for future in concurrent.futures.as_completed(futures):
                n = futures[future]
                outcomes[n] = future.result()
                log(_summary(n, outcomes[n]))
    return {n: outcomes[n] for n in order}


def paired_against(results: dict, name: str = "hyperpm") -> dict[str, float]:
    """Per-window win rate of ``name`` against every other predictor (same test windows)."""
    if name not in results:
        return {}
    mine = results[name]["errors"]
    return {n: paired_win_rate(mine, r["errors"]) for n, r in results.items() if n != name}


def _cost(preset, name: str) -> float:
    config = preset.train_config(name)
    steps = config.epochs * (config.steps_per_epoch or 1000)
    return steps * (0.1 if preset.spec(name).mode == "single" else 1.0)


def _train_one(system_name: str, name: str, data_path, runs_dir: Path, preset_name: str,
               seed: int, progress_factory, print_epochs: bool | None, reuse: bool = False
               ) -> dict:
    """Train one predictor (in this process or a worker) and summarise the outcome."""
    from hypermpc.systems.registry import get_system

    spec = get_system(system_name).preset(preset_name).spec(name)
    init = runs_dir / spec.init_from if spec.init_from else None

    def on_epoch(record: dict) -> None:
        print(f"  [{name}] epoch {record['epoch'] + 1}/{record['epochs']}: train loss "
              f"{record['train_loss']:.4g}, val error {record['val_error']:.4g} "
              f"(best {record['best_val_error']:.4g}), {record['elapsed_s']:.0f} s",
              file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    if reuse:
        train = get_system(system_name).preset(preset_name).train_config(name, seed=seed)
        done = completed_run(runs_dir / name, spec, preset_name, seed, train)
        if done is not None:
            return {**done, "seconds": 0.0, "mode": spec.mode, "batch_size": spec.batch_size,
                    "status": "completed (reused)"}
    try:
        result = train_run(system_name, name, data_path, runs_dir / name,
                           preset_name=preset_name, seed=seed, init_run=init,
                           progress=progress_factory(name) if progress_factory else None,
                           on_epoch=on_epoch if print_epochs else None)
        status = result.stopped
    except TrainingDiverged as exc:
        result, status = exc.result, str(exc)
    return {"best_val_error": result.best_val_error, "best_epoch": result.best_epoch,
            "status": status, "seconds": time.perf_counter() - t0,
            "mode": spec.mode, "batch_size": spec.batch_size}


def completed_run(run_dir: Path, spec, preset_name: str, seed: int, train=None
                  ) -> dict | None:
    """The outcome of an earlier completed run with the same settings, or None.

    Same settings: predictor spec, preset name, seed and, when ``train`` (the
    :class:`~hypermpc.training.trainer.TrainConfig` it would be trained with) is given, the
    whole optimisation schedule — a preset whose epochs changed must not reuse old runs.
    """
    try:
        config = json.loads((Path(run_dir) / "config.json").read_text())
        history = json.loads((Path(run_dir) / "history.json").read_text())
    except (OSError, ValueError):
        return None
    try:
        same_spec = PredictorSpec.from_dict(config["predictor"]) == spec
    except (KeyError, TypeError, ValueError):
        return None
    same_train = train is None or config.get("train") == json.loads(json.dumps(asdict(train)))
    same = (same_spec and same_train and config.get("preset") == preset_name
            and config.get("train", {}).get("seed") == seed
            and history.get("stopped") == "completed" and (Path(run_dir) / "best.eqx").exists())
    if not same:
        return None
    return {"best_val_error": history["best_val_error"], "best_epoch": history["best_epoch"]}


def _summary(name: str, outcome: dict) -> str:
    return (f"  {name} ({outcome['mode']}, batch {outcome['batch_size']}): best validation "
            f"error {outcome['best_val_error']:.4g} at epoch {outcome['best_epoch']} "
            f"({outcome['seconds']:.0f} s, {outcome['status']})")
