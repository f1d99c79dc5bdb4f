"""Experiment pipeline: data -> split -> windows -> train -> evaluate, shared by the CLI.

Every function here reads and writes files (run directories, datasets); the numerics live
in :mod:`hypermpc.training` and :mod:`hypermpc.evaluation`.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import jax
import numpy as np

from hypermpc.data import (
    DataError,
    Dataset,
    Windows,
    load_dataset,
    make_windows,
    split_episodes,
)
from hypermpc.evaluation.metrics import prediction_metrics
from hypermpc.predictors import HistoryNormaliser, Predictor, build_predictor
from hypermpc.predictors.specs import float_dtype
from hypermpc.systems.registry import ExperimentPreset, SystemDef, get_system
from hypermpc.training import checkpoint as ckpt
from hypermpc.training.trainer import TrainResult, evaluate_windows, fit, to_batch

__all__ = ["load_system_data", "split_windows", "train_run", "evaluate_runs"]


def load_system_data(system: SystemDef, data_path: str | Path, preset: ExperimentPreset
                     ) -> tuple[Dataset, dict[str, list[str]]]:
    """Load a dataset for ``system`` and split it by episode.

    The system's ``fixed_split`` is used when it has one (a published split by run);
    otherwise 70/20/10 by episode with the preset's ``split_seed``.

    Raises:
        DataError: if the data cannot be loaded or lacks episodes of the fixed split.
    """
    min_length = preset.history + preset.horizon
    if system.load_data is not None:
        dataset = system.load_data(data_path, min_length)
    else:
        dataset = load_dataset(data_path, system.model, min_length=min_length)
    if system.fixed_split is not None:
        missing = sorted({i for ids in system.fixed_split.values() for i in ids}
                         - set(dataset.ids))
        if missing:
            raise DataError(f"{data_path}: the fixed {system.name} split needs episodes "
                            f"{missing}, which are not in the data")
        return dataset, {k: list(v) for k, v in system.fixed_split.items()}
    train, val, test = split_episodes(dataset.ids, seed=preset.split_seed)
    return dataset, {"train": train, "val": val, "test": test}


def split_windows(dataset: Dataset, ids: list[str], preset: ExperimentPreset, split: str
                  ) -> Windows:
    stride = {"train": preset.stride_train, "val": preset.stride_val,
              "test": preset.stride_test}[split]
    return make_windows(dataset.subset(ids), preset.history, preset.horizon, stride)


def _theta_init(init_run: str | Path | None, model) -> np.ndarray | None:
    if init_run is None:
        return None
    predictor, config = ckpt.load_run(init_run)
    if config["model"] != model.name:
        raise ckpt.CheckpointError(
            f"--init {init_run}: it was trained for model {config['model']!r}, not "
            f"{model.name!r}")
    return np.asarray(predictor.theta_const, dtype=float)


def train_run(system_name: str, predictor_name: str, data_path: str | Path,
              run_dir: str | Path, *, preset_name: str = "quick", epochs: int | None = None,
              seed: int = 0, init_run: str | Path | None = None, resume: bool = False,
              progress=None, on_epoch=None) -> TrainResult:
    """Train one predictor on a dataset and write its run directory.

    Args:
        system_name: ``pendulum``, ...
        predictor_name: a name of SPEC §4.
        data_path: dataset folder or schema file.
        run_dir: output run directory.
        preset_name: ``quick`` or ``paper`` (or ``tiny`` for tests).
        epochs: override the preset's epochs.
        seed: training seed.
        init_run: run directory whose θ initialises this predictor (normally ``const_l``'s).
        resume: continue an interrupted run in ``run_dir``.
        progress: progress-bar factory (see :func:`hypermpc.training.trainer.fit`).
        on_epoch: per-epoch callback (see :func:`hypermpc.training.trainer.fit`).
    """
    system = get_system(system_name)
    preset = system.preset(preset_name)
    spec = preset.spec(predictor_name)
    dataset, split = load_system_data(system, data_path, preset)
    train = split_windows(dataset, split["train"], preset, "train")
    val = split_windows(dataset, split["val"], preset, "val")
    normaliser = HistoryNormaliser.fit(system.model, train.history_states,
                                       train.history_controls)
    theta_init = _theta_init(init_run, system.model) if spec.init_from else None
    predictor = build_predictor(spec, system.model, normaliser, horizon=preset.horizon,
                                theta_init=theta_init, key=jax.random.PRNGKey(seed))
    config = preset.train_config(predictor_name, epochs=epochs, seed=seed)
    run_config = {
        "system": system.name, "model": system.model.name, "preset": preset.name,
        "predictor": spec.to_dict(), "normaliser": ckpt.normaliser_to_dict(normaliser),
        "history": preset.history, "horizon": preset.horizon,
        "sample_time": dataset.schema.sample_time,
        "theta_init": (system.model.nominal if theta_init is None else theta_init).tolist(),
        "init_run": None if init_run is None else str(init_run),
        "train": asdict(config), "state_weights": list(system.state_weights),
        "schema": dataset.schema.to_dict(), "split": split,
    }
    return fit(predictor, spec, config, train, val, dt=dataset.schema.sample_time,
               weights=np.asarray(system.state_weights), run_dir=run_dir,
               run_config=run_config, resume=resume, progress=progress, on_epoch=on_epoch)


def evaluate_runs(data_path: str | Path, run_dirs: list[str | Path], *, split: str = "test",
                  preset_name: str | None = None) -> dict[str, dict]:
    """Long-horizon errors of trained runs on a split of the dataset they were trained on.

    Returns:
        ``predictor name -> {"metrics": PredictionMetrics, "errors", "predicted",
        "theta_half", "windows", "predictor"}`` in the order given; improvement is against
        the system's reference predictor when it is among the runs.
    """
    loaded: list[tuple[Predictor, dict]] = [ckpt.load_run(r) for r in run_dirs]
    if not loaded:
        raise ValueError("evaluate: give at least one RUN_DIR")
    systems = {c["system"] for _, c in loaded}
    if len(systems) != 1:
        raise ValueError(f"evaluate: runs belong to different systems {sorted(systems)}")
    system = get_system(systems.pop())
    preset = system.preset(preset_name or loaded[0][1]["preset"])
    dataset, default_split = load_system_data(system, data_path, preset)
    results: dict[str, dict] = {}
    for (predictor, config), run_dir in zip(loaded, run_dirs, strict=True):
        ids = config["split"][split] if "split" in config else default_split[split]
        missing = sorted(set(ids) - set(dataset.ids))
        if missing:
            raise ValueError(f"{run_dir}: the {split} episodes {missing[:5]} are not in "
                             f"{data_path}; evaluate on the dataset the run was trained on")
        windows = split_windows(dataset, ids, preset, split)
        errors, predicted, theta_half = evaluate_windows(
            predictor, to_batch(windows, float_dtype(predictor)), dt=config["sample_time"],
            weights=np.asarray(config["state_weights"]))
        name = config["predictor"]["name"]
        results[name] = {"errors": errors, "predicted": predicted, "theta_half": theta_half,
                         "windows": windows, "predictor": predictor, "config": config,
                         "run_dir": str(run_dir)}
    ref = results.get(system.reference)
    ref_error = float(np.mean(ref["errors"])) if ref is not None else None
    for name, res in results.items():
        res["metrics"] = prediction_metrics(res["errors"], res["predicted"],
                                            res["windows"].states, system.model.state_names,
                                            None if name == system.reference else ref_error)
        if name == system.reference:  # exactly 0 by definition, not -0.00 from rounding
            res["metrics"] = replace(res["metrics"], improvement_pct=0.0)
    return results
