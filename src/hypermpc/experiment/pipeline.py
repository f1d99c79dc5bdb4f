"""Data → split → windows → train → evaluate, for any system; files and checks at this edge.

Run directories have a contract here: a command holds a lock on the folder it writes; an
existing run is continued only with ``resume`` (and only with the same configuration) and
replaced only with ``overwrite``; a run records the fingerprint of its data, and
evaluation on other data is refused (or, when allowed, warned about).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import jax
import numpy as np

from hypermpc._env import environment
from hypermpc._io import LOCK_FILE, FolderLock
from hypermpc.data import DataError, FutureControls, make_windows
from hypermpc.data.fingerprint import episodes_digest, fingerprint
from hypermpc.errors import ConfigError
from hypermpc.evaluation.metrics import prediction_metrics
from hypermpc.experiment.registry import system_of
from hypermpc.experiment.splits import (
    load_dataset_of,
    load_system_data,
    read_split_file,
    split_windows,
)
from hypermpc.experiment.system import System, with_override, with_window
from hypermpc.predictors import HistoryNormaliser, build_predictor
from hypermpc.predictors.specs import float_dtype
from hypermpc.training.checkpoint import (
    BEST_FILE,
    HISTORY_FILE,
    RESUME_FILE,
    CheckpointError,
    RunHistory,
    load_run,
)
from hypermpc.training.run_config import CONFIG_FILE, NormaliserConfig, RunConfig
from hypermpc.training.trainer import TrainResult, evaluate_windows, fit, to_batch

__all__ = ["load_system_data", "split_windows", "train_run", "evaluate_runs", "RunExists",
           "OtherDataWarning", "TrainOutcome"]

RUN_FILES = (CONFIG_FILE, BEST_FILE, HISTORY_FILE, RESUME_FILE)
_REUSE_KEYS = ("system", "model", "model_signature", "preset", "predictor", "normaliser",
               "history", "horizon", "stride_test", "sample_time", "theta_init", "train",
               "state_weights", "split", "data.schema", "data.splits", "train_future")
"""What must be equal for ``reuse`` to keep a completed run (not paths or versions)."""
_RESUME_KEYS = tuple(k for k in _REUSE_KEYS if k != "train")


class RunExists(CheckpointError):
    """The output folder holds a run (or other files) the command would replace; the
    message names the option that continues or replaces it, or the user picks another."""


class OtherDataWarning(UserWarning):
    """Runs evaluated on other data than they were trained on (``allow_other_data``)."""


@dataclass(frozen=True)
class TrainOutcome:
    """What :func:`train_run` did: trained (``result``) or kept a completed run."""

    name: str
    status: str
    best_val_error: float
    best_epoch: int
    reused: bool = False
    result: TrainResult | None = None


def _theta_init(init_run, model) -> np.ndarray | None:
    if init_run is None:
        return None
    predictor, config = load_run(init_run)
    if config.model != model.name:
        raise CheckpointError(f"--init {init_run}: it is a run of the model {config.model!r}, "
                              f"not {model.name!r}; initialise from a run of the same system")
    return np.asarray(predictor.theta_const, dtype=float)


def _weights_start(run_dir, spec, model):
    """``(predictor, config)`` of the run a fine-tuning starts from.

    Raises:
        CheckpointError: not a run of the same predictor and model.
    """
    predictor, config = load_run(run_dir)
    if config.model != model.name or config.predictor.name != spec.name:
        raise CheckpointError(f"--weights-from {run_dir}: it is a run of {config.name!r} on "
                              f"the model {config.model!r}; fine-tuning needs a run of "
                              f"{spec.name!r} on {model.name!r}")
    if config.predictor != spec:
        raise CheckpointError(f"--weights-from {run_dir}: its {spec.name!r} has other "
                              "settings than the preset's (architecture, penalty or batch); "
                              "fine-tune with the preset it was trained with")
    return predictor, config


def _prepare_folder(run_dir: Path, config: RunConfig, resume: bool, overwrite: bool,
                    reuse: bool) -> str:
    """``fresh``, ``resume`` or ``reuse`` for this run directory, or an error saying why not."""
    entries = [p for p in run_dir.iterdir() if p.name != LOCK_FILE] if run_dir.exists() else []
    if not entries:
        return "fresh"
    if not (run_dir / CONFIG_FILE).exists():
        raise RunExists(f"{run_dir} is not empty and not a hypermpc run directory; choose "
                        "another --out")
    try:
        stored = RunConfig.read(run_dir)
        # killed before its first epoch was recorded: nothing to keep but the configuration
        status = (RunHistory.status_of(run_dir) if (run_dir / HISTORY_FILE).exists()
                  else "interrupted")
    except CheckpointError as exc:
        if overwrite:
            return _clear(run_dir)
        raise RunExists(f"{exc}. Pass --overwrite to replace it.") from None
    if reuse and status == "completed" and (run_dir / BEST_FILE).exists() and \
            not stored.differences(config, _REUSE_KEYS):
        return "reuse"
    if overwrite or reuse:
        return _clear(run_dir)
    if not resume:
        raise RunExists(f"{run_dir} already holds a {status} run of {stored.name!r}; pass "
                        "--resume to continue it or --overwrite to replace it")
    differ = stored.differences(config, _RESUME_KEYS)
    if stored.train.epochs > config.train.epochs:
        differ.append(f"train.epochs: {stored.train.epochs} → {config.train.epochs} (fewer)")
    rest = replace(stored.train, epochs=config.train.epochs)
    if rest != config.train:
        differ += RunConfig.differences(replace(stored, train=rest), config, ("train",))
    if differ:
        raise RunExists(f"{run_dir}: --resume with another configuration than the stored "
                        "run's:\n  " + "\n  ".join(differ)
                        + "\nresume with the same settings (only more --epochs), or pass "
                        "--overwrite to start again")
    _remove_temporary_files(run_dir)
    return "resume"


def _remove_temporary_files(run_dir: Path) -> None:
    """Temporary files of atomic writes a killed process left (never renamed into place)."""
    for name in RUN_FILES:
        for tmp in run_dir.glob(f".{name}.*.tmp"):
            tmp.unlink()


def _clear(run_dir: Path) -> str:
    for name in RUN_FILES:
        (run_dir / name).unlink(missing_ok=True)
    _remove_temporary_files(run_dir)
    leftover = [p.name for p in run_dir.iterdir() if p.name != LOCK_FILE]
    if leftover:
        raise RunExists(f"{run_dir} holds other files {leftover[:5]}; it was not replaced")
    return "fresh"


def train_run(system: System, predictor_name: str, data_path: str | Path,
              run_dir: str | Path, *, preset_name: str = "quick", epochs: int | None = None,
              seed: int = 0, init_run: str | Path | None = None, resume: bool = False,
              overwrite: bool = False, reuse: bool = False, progress=None, on_epoch=None,
              override: dict | None = None, split_file: str | Path | None = None,
              weights_from: str | Path | None = None,
              future: FutureControls = FutureControls.APPLIED) -> TrainOutcome:
    """Train one predictor on a dataset into ``run_dir`` (holding its lock meanwhile).

    Args:
        system: the system.
        predictor_name: a name of the preset (one of the paper's predictors or a variant the
            system declares).
        data_path: dataset folder, schema file or the system's log file.
        run_dir: output run directory.
        preset_name: the system's preset.
        epochs: override the preset's number of epochs.
        seed: training seed.
        init_run: run directory whose θ initialises this predictor (normally ``const_l``'s).
        resume: continue the run in ``run_dir`` (same configuration, as many or more epochs).
        overwrite: replace a run already in ``run_dir``.
        reuse: keep a completed run with the same configuration and data; train otherwise
            (replacing what is there).
        progress, on_epoch: see :func:`hypermpc.training.trainer.fit`.
        override: ``{field: value}`` settings of the predictor or its optimisation that
            differ from the preset's (a sweep's value; see
            :func:`hypermpc.experiment.system.with_override`); recorded in the run's
            configuration.
        split_file: the episodes of each split as a JSON file (:func:`read_split_file`)
            instead of the system's split.
        weights_from: a trained run of the same predictor whose weights, θ and input
            normalisation this run starts from (fine-tuning on other data, e.g. closed-loop
            episodes); ``init_run`` is then not used.
        future: the controls the training windows' horizon holds (planned: the plans of
            the episodes that have them, :attr:`~hypermpc.data.Episode.planned`, and the
            applied controls of the others); validation stays on the applied ones, what
            the predictor is measured by.

    Raises:
        DataError: the data cannot be loaded.
        RunExists: ``run_dir`` holds something this call may not replace or continue.
        hypermpc._io.LockedError: another command is writing ``run_dir``.
        TrainingDiverged: the loss became NaN/inf (the run is kept, status ``diverged``).
    """
    run_dir = Path(run_dir)
    preset = with_window(system.preset(preset_name), override)
    spec = preset.spec(predictor_name)
    train_config = preset.train_config(predictor_name, epochs=epochs, seed=seed)
    for name, value in (override or {}).items():
        spec, train_config = with_override(spec, train_config, name, value)
    dataset, split = load_system_data(system, data_path, preset, split_file=split_file)
    train = split_windows(dataset, split["train"], preset, "train", extras=False,
                          future=future)
    val = split_windows(dataset, split["val"], preset, "val", extras=False)
    model = system.model
    start = None if weights_from is None else _weights_start(weights_from, spec, model)
    normaliser = (HistoryNormaliser.fit(model, train.history_states, train.history_controls,
                                        rates=spec.history_rates)
                  if start is None else start[1].normaliser.build())
    theta_init = (np.asarray(start[1].theta_init) if start is not None else
                  _theta_init(init_run, model) if spec.init_from else None)
    config = RunConfig.for_model(
        model, system=system.name, system_source=system.source, preset=preset.name,
        predictor=spec, normaliser=NormaliserConfig.of(normaliser), history=preset.history,
        horizon=preset.horizon, stride_test=preset.stride_test,
        sample_time=dataset.schema.sample_time,
        theta_init=tuple((model.nominal if theta_init is None else theta_init).tolist()),
        train=train_config,
        state_weights=tuple(system.state_weights), schema=dataset.schema,
        split={k: tuple(v) for k, v in split.items()},
        data={**fingerprint(dataset, split), "path": str(Path(data_path).resolve())},
        environment=environment(),
        init_run=None if init_run is None or start is not None else str(init_run),
        weights_run=None if weights_from is None else str(weights_from),
        train_future=FutureControls(future))
    with FolderLock(run_dir, "run directory"):
        mode = _prepare_folder(run_dir, config, resume, overwrite, reuse)
        if mode == "reuse":
            history = RunHistory.read(run_dir)
            return TrainOutcome(spec.name, history.status, history.best_val_error,
                                history.best_epoch, reused=True)
        predictor = start[0] if start is not None else build_predictor(
            spec, model, normaliser, horizon=preset.horizon, theta_init=theta_init,
            key=jax.random.PRNGKey(seed), sample_time=dataset.schema.sample_time)
        result = fit(predictor, spec, config.train, train, val,
                     dt=dataset.schema.sample_time, weights=np.asarray(system.state_weights),
                     run_dir=run_dir, run_config=config, resume=mode == "resume",
                     progress=progress, on_epoch=on_epoch)
    return TrainOutcome(spec.name, result.status, result.best_val_error, result.best_epoch,
                        result=result)


def _row_names(configs: list[RunConfig], run_dirs: list[Path]) -> list[str]:
    """Predictor names; runs sharing one are named by their folder (then by their path)."""
    names = [c.name for c in configs]
    out = []
    for name, run_dir in zip(names, run_dirs, strict=True):
        if names.count(name) == 1:
            out.append(name)
        else:
            same = [d for n, d in zip(names, run_dirs, strict=True) if n == name]
            folder = run_dir.name if [d.name for d in same].count(run_dir.name) == 1 \
                else str(run_dir)
            out.append(f"{name} ({folder})")
    return out


def evaluate_runs(data_path: str | Path, run_dirs, *, split: str = "test",
                  allow_other_data: bool = False, split_file: str | Path | None = None,
                  reference: str | None = None) -> dict[str, dict]:
    """Long-horizon errors of trained runs on a split of the data they were trained on.

    Each run is evaluated on its own windows (its history, horizon and stride). A run whose
    split is not the same data (episode ids and contents) as it was trained with is an
    error unless ``allow_other_data`` (then a :class:`OtherDataWarning`). ``split="all"``
    evaluates every episode of held-out data (a :class:`OtherDataWarning` when it holds
    the run's training episodes); ``split_file`` evaluates exactly the test episodes a
    split file lists (:func:`read_split_file`), warned about alike.

    Args:
        reference: the row (predictor name) improvements are measured against; default the
            system's reference predictor when it is among the runs, else the first constant
            predictor (``const_*``) among them; no improvements without one.

    Returns:
        ``row name -> {"metrics": PredictionMetrics, "errors", "predicted", "theta_half",
        "windows", "predictor", "config", "run_dir", "is_reference"}`` in the order given;
        the row name is the predictor's (with the folder when two runs share it);
        improvement is against ``reference`` for the runs on the same windows.

    Raises:
        ConfigError: no runs, runs of different systems, or an unknown ``reference``.
        CheckpointError: a folder is not a usable run directory.
        DataError: the data cannot be loaded, lack the run's episodes or are other data.
    """
    run_dirs = [Path(r) for r in run_dirs]
    if not run_dirs:
        raise ConfigError("evaluate: give at least one RUN_DIR")
    loaded = [load_run(r) for r in run_dirs]
    configs = [c for _, c in loaded]
    systems = sorted({c.system for c in configs})
    if len(systems) != 1:
        raise ConfigError(f"evaluate: the runs belong to different systems {systems}; "
                          "evaluate the runs of one system at a time")
    system = system_of(configs[0])
    if system.data.load is not None and Path(data_path).is_dir():
        schema = next((Path(data_path) / n for n in ("schema.json", "schema.toml")
                       if (Path(data_path) / n).is_file()), None)
        held = "" if schema is None else " (a dataset folder with a schema)"
        raise DataError(f"{run_dirs[0]} is a {system.name} run, whose data are "
                        f"{system.data.help}; {data_path} is a folder{held}: evaluate on the "
                        "data the run was trained on")
    min_length = min(c.history + c.horizon for c in configs)
    dataset = load_dataset_of(system, data_path, min_length)  # each run has its own split
    results: dict[str, dict] = {}
    chosen = None if split_file is None else read_split_file(split_file, dataset,
                                                              need_training=False)["test"]
    for (predictor, config), run_dir, row in zip(loaded, run_dirs,
                                                 _row_names(configs, run_dirs), strict=True):
        if chosen is not None:
            ids = list(chosen)
            missing = []
            if set(ids) & set(config.split.get("train", ())):
                warnings.warn(f"{run_dir}: --split {split_file} lists episodes the run was "
                              "trained on", OtherDataWarning, stacklevel=2)
        elif split == "all":
            ids = list(dataset.ids)
            if _holds_training_episodes(dataset, config):
                warnings.warn(f"{run_dir}: {data_path} holds the episodes the run was "
                              "trained on; --split all is meant for held-out data (e.g. "
                              "generated with another seed)", OtherDataWarning, stacklevel=2)
            missing = []
        else:
            ids = list(config.split[split])
            missing = sorted(set(ids) - set(dataset.ids))
        if missing:
            raise DataError(f"{run_dir}: the {split} episodes {missing[:5]} are not in "
                            f"{data_path}; evaluate on the data the run was trained on")
        stored = None if split == "all" or chosen is not None else \
            config.data.get("splits", {}).get(split)
        if stored is not None and stored != episodes_digest(dataset, ids):
            message = (f"{run_dir}: {data_path} is not the data the run was trained on (its "
                       f"{split} episodes have the same ids but other contents)")
            if not allow_other_data:
                raise DataError(message + "; evaluate on the training data, or pass "
                                "--allow-other-data to evaluate anyway")
            warnings.warn(message, OtherDataWarning, stacklevel=2)
        windows = make_windows(dataset.subset(ids), config.history, config.horizon,
                               config.stride_test)
        errors, predicted, theta_half = evaluate_windows(
            predictor, to_batch(windows, float_dtype(predictor)), dt=config.sample_time,
            weights=np.asarray(config.state_weights), columns=_base_columns(predictor, config))
        results[row] = {"errors": errors, "predicted": predicted, "theta_half": theta_half,
                        "windows": windows, "predictor": predictor, "config": config,
                        "run_dir": str(run_dir)}
    names = [r["config"].name for r in results.values()]
    if reference is not None and reference not in results and reference not in names:
        raise ConfigError(f"--reference {reference}: not among the runs {list(results)}")
    if reference is None:  # the system's, else the first constant model (a type, not a name)
        from hypermpc.predictors import ConstantPredictor

        reference = system.reference if system.reference in names else next(
            (r["config"].name for r in results.values()
             if isinstance(r["predictor"], ConstantPredictor)), None)
    ref = next((r for k, r in results.items()
                if reference is not None and reference in (k, r["config"].name)), None)
    for res in results.values():
        comparable = ref is not None and res["errors"].shape == ref["errors"].shape and \
            _same_windows(res["config"], ref["config"])
        is_ref = res is ref
        ref_error = float(np.mean(ref["errors"])) if comparable and not is_ref else None
        metrics = prediction_metrics(res["errors"], res["predicted"], res["windows"].states,
                                     system.model.state_names, ref_error)
        # the reference's improvement is exactly 0 by definition, not -0.00 from rounding
        res["metrics"] = replace(metrics, improvement_pct=0.0) if is_ref else metrics
        res["is_reference"] = is_ref
    return results


def _holds_training_episodes(dataset, config: RunConfig) -> bool:
    """Whether ``dataset`` holds the run's training episodes (same ids and contents)."""
    ids = list(config.split.get("train", ()))
    stored = config.data.get("splits", {}).get("train")
    return bool(ids) and stored is not None and set(ids) <= set(dataset.ids) and \
        stored == episodes_digest(dataset, ids)


def _base_columns(predictor, config: RunConfig) -> tuple[int, ...] | None:
    """The analytic model's parameters among a predictor's (a residual variant appends its
    network's weights, constant over the horizon, which θ of the results leaves out)."""
    n_base = len(config.model_signature["parameters"])
    return None if predictor.model.n_params == n_base else tuple(range(n_base))


def _same_windows(a: RunConfig, b: RunConfig) -> bool:
    return (a.history, a.horizon, a.stride_test, a.split.get("test")) == \
        (b.history, b.horizon, b.stride_test, b.split.get("test"))
