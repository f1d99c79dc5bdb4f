"""``hypermpc control SYSTEM``: one trained run (or an oracle) on one closed-loop task."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from hypermpc._env import environment
from hypermpc._io import FolderLock, atomic_write_json
from hypermpc.experiment.figures import closed_loop_figures
from hypermpc.experiment.logged_data import save_closed_loop_data
from hypermpc.experiment.system import ChoiceError, ClosedLoop, System
from hypermpc.mpc.closed_loop import episode_record, run_controller
from hypermpc.training.checkpoint import CheckpointError, RunHistory
from hypermpc.training.run_config import RunConfig

__all__ = ["run_control", "check_controllable", "save_closed_loop_data", "DATA_FOLDER"]

CONTROL_FILE = "control.json"
DATA_FOLDER = "data"
"""The dataset of a ``control --log-data`` run, inside its output folder."""


def check_controllable(system: System, run_dir: str | Path, force: bool = False) -> RunConfig:
    """The run's configuration, if the run may control ``system``'s tasks.

    Raises:
        CheckpointError: not a run directory, a run of another system, or (unless
            ``force``) a run that diverged or never improved on its initial weights.
    """
    config = RunConfig.read(run_dir)
    if config.system != system.name:
        raise CheckpointError(f"{run_dir} is a run of the {config.system!r} system, not "
                              f"{system.name!r}; control it with `hypermpc control "
                              f"{config.system}` or train a run with `hypermpc train "
                              f"{system.name}`")
    history = RunHistory.read(run_dir)
    if not force and (history.status == "diverged" or not history.improved):
        why = (f"diverged ({history.reason})" if history.status == "diverged" else
               f"never improved on its initial weights (best validation error "
               f"{history.best_val_error:.4g}, initial {history.initial_val_error:.4g})"
               if history.best_val_error is not None and history.initial_val_error is not None
               else "never improved on its initial weights")
        raise CheckpointError(f"{run_dir}: the run {why}; retrain it, or pass --force to "
                              "control with it anyway")
    return config


def run_control(system: System, decl: ClosedLoop, settings, run_dir: str | Path, out: Path,
                *, oracle: str | None = None, force: bool = False, overwrite: bool = False,
                data_path=None, log_data: bool = False, log=print) -> dict:
    """Run every episode of the task with one controller; write ``control.json`` + figures.

    Args:
        system, decl: the system and its task.
        settings: the task's settings.
        run_dir: the trained run (for an oracle: the run whose θ_const it starts from).
        out: output folder (checked and locked before any episode runs).
        oracle: the name of one of the task's oracles, or None for the run's predictor.
        force: control with a diverged or never-improved run.
        overwrite: replace an earlier ``control.json`` in ``out``.
        data_path: the data of a task that takes its episodes from data (default: the data
            the run was trained on).
        log_data: also write the episodes as a dataset of the predictor's model in
            ``out/data`` (:func:`save_closed_loop_data`).
        log: one-line printer.

    Returns:
        The ``control.json`` content.
    """
    config = check_controllable(system, run_dir, force)
    if oracle is not None and decl.oracle(oracle) is None:
        raise ChoiceError(f"task {decl.name!r} has no oracle {oracle!r}; its oracles are "
                          f"{[o.name for o in decl.oracles]}")
    name = oracle or config.name
    with FolderLock(out, "control output folder"):
        if (out / CONTROL_FILE).exists() and not overwrite:
            raise CheckpointError(f"{out / CONTROL_FILE} exists; pass --overwrite to replace "
                                  "it or choose another --out")
        from hypermpc.experiment.job_functions import make_task

        task = make_task(system, decl, settings, data_path or config.data.get("path"))
        result = run_controller(task, run_dir, oracle=oracle, name=name, log=log,
                                keep_data=log_data)
        figures = ([] if decl.figure is None else
                   closed_loop_figures(out / "figures", decl, task, {name: result}))
        report = {"system": system.name, "task": decl.name, "controller": name,
                  "run_dir": str(run_dir), "mpc": {name: result["summary"]},
                  "settings": asdict(settings),
                  "episodes": [episode_record(e) for e in result["episodes"]],
                  "figures": [str(Path(p).relative_to(out)) for p in figures],
                  "environment": environment()}
        if log_data:
            save_closed_loop_data(out / DATA_FOLDER, result["episodes"], task, config)
            report["data"] = DATA_FOLDER
        atomic_write_json(out / CONTROL_FILE, report)
    return report
