"""Run directories: weights, the run's history and status, the resume state, loading a run.

Files (all written atomically): ``config.json`` (:class:`~hypermpc.training.run_config.
RunConfig`), ``best.eqx`` (the weights selected on validation), ``history.json``
(:class:`RunHistory`: per-epoch losses and the status), ``resume.eqx`` (:class:`ResumeState`:
weights, optimiser state, PRNG key and the shuffling generator's state after an epoch).

Status: ``running`` while a process trains (shown as ``interrupted`` once no process holds
the run's lock), ``interrupted`` (stopped before its schedule ended: Ctrl-C, a kill, a
time budget), ``diverged`` (NaN/inf loss), ``completed`` (every configured epoch done).
"""

from __future__ import annotations

import enum
import io
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from hypermpc._io import FolderLock, atomic_write_bytes, atomic_write_json, read_json
from hypermpc.predictors import Predictor, build_predictor
from hypermpc.training.run_config import CONFIG_FILE, CheckpointError, RunConfig

__all__ = ["CheckpointError", "save_weights", "load_weights", "skeleton_from_config",
           "load_run", "RunHistory", "RunStatus", "ResumeState", "STATUSES", "CONFIG_FILE",
           "BEST_FILE", "RESUME_FILE", "HISTORY_FILE"]

BEST_FILE = "best.eqx"
RESUME_FILE = "resume.eqx"
HISTORY_FILE = "history.json"


class RunStatus(enum.StrEnum):
    """Where a training run stands (``history.json``'s ``status``; a ``str`` enumeration, so
    the file keeps the plain names)."""

    RUNNING = "running"
    """Training, or stopped without a chance to say so (:meth:`RunHistory.status_of` tells
    the two apart by the run folder's lock)."""
    INTERRUPTED = "interrupted"
    """Stopped early (an exception, Ctrl-C, the time budget): ``--reuse-runs``/``resume``
    continue it from its last epoch."""
    DIVERGED = "diverged"
    """The loss became NaN/inf; ``best.eqx`` holds the last good weights."""
    COMPLETED = "completed"
    """Every epoch of the schedule ran."""


STATUSES = tuple(s.value for s in RunStatus)


def save_weights(path: str | Path, tree: Any) -> Path:
    """Serialise the arrays of a pytree (predictor, optimiser state, ...) atomically."""
    buffer = io.BytesIO()
    eqx.tree_serialise_leaves(buffer, tree)
    return atomic_write_bytes(path, buffer.getvalue())


def load_weights(path: str | Path, like: Any) -> Any:
    """Load arrays saved by :func:`save_weights` into a pytree of the same structure."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path} does not exist; train first or check the run directory")
    try:
        with open(path, "rb") as fh:
            return eqx.tree_deserialise_leaves(fh, like)
    except Exception as exc:  # noqa: BLE001 - re-raised with the file name and a fix
        raise CheckpointError(
            f"{path} is truncated or does not match the predictor described by "
            f"{path.parent / CONFIG_FILE} ({type(exc).__name__}: {exc}); retrain the run "
            "(`hypermpc train ... --overwrite`)") from None


def skeleton_from_config(config: RunConfig) -> Predictor:
    """Rebuild a predictor with the stored structure (weights are loaded separately)."""
    return build_predictor(config.predictor, config.resolve_model(), config.normaliser.build(),
                           horizon=config.horizon, theta_init=np.asarray(config.theta_init),
                           key=jax.random.PRNGKey(0), sample_time=config.sample_time)


def load_run(run_dir: str | Path) -> tuple[Predictor, RunConfig]:
    """Load the validation-selected predictor of a run and its configuration.

    Raises:
        CheckpointError: the folder is not a (complete, current) run directory.
    """
    config = RunConfig.read(run_dir)
    predictor = load_weights(Path(run_dir) / BEST_FILE, skeleton_from_config(config))
    return predictor, config


@dataclass
class RunHistory:
    """``history.json``: the run's status and per-epoch records.

    Attributes:
        status: a :class:`RunStatus`.
        reason: why it stopped when not ``completed`` (empty otherwise).
        epochs: epochs the schedule asks for.
        best_epoch: epoch of ``best.eqx`` (−1: no epoch improved on the initial weights).
        best_val_error: its validation error (None before the first finite one).
        initial_val_error: the validation error of the initial weights (None if not finite).
        history: one record per finished epoch (epoch, train_loss, val_error, elapsed_s).
    """

    status: RunStatus
    epochs: int
    reason: str = ""
    best_epoch: int = -1
    best_val_error: float | None = None
    initial_val_error: float | None = None
    history: list[dict] = field(default_factory=list)

    def write(self, run_dir: str | Path) -> Path:
        return atomic_write_json(Path(run_dir) / HISTORY_FILE, asdict(self))

    @classmethod
    def read(cls, run_dir: str | Path) -> RunHistory:
        path = Path(run_dir) / HISTORY_FILE
        data = read_json(path, CheckpointError)
        try:
            history = cls(**data)
        except TypeError as exc:
            raise CheckpointError(f"{path}: not a hypermpc run history ({exc}); retrain the "
                                  "run") from None
        if history.status not in STATUSES:
            raise CheckpointError(f"{path}: unknown status {history.status!r}")
        history.status = RunStatus(history.status)
        return history

    @classmethod
    def status_of(cls, run_dir: str | Path) -> RunStatus:
        """The run's status; ``RUNNING`` with no process holding its lock is ``INTERRUPTED``."""
        status = cls.read(run_dir).status
        if status is RunStatus.RUNNING and not FolderLock.is_held(run_dir):
            return RunStatus.INTERRUPTED
        return status

    @property
    def improved(self) -> bool:
        """True when the selected weights beat the initial ones on validation."""
        if self.best_epoch < 0 or self.best_val_error is None:
            return False
        return self.initial_val_error is None or self.best_val_error < self.initial_val_error


@dataclass
class ResumeState:
    """Everything the training loop needs to continue after epoch ``epochs_done − 1``."""

    params: Any
    opt_state: Any
    best_params: Any
    key: Any
    epochs_done: int
    best_epoch: int
    best_val: float
    rng_state: dict

    def _tree(self) -> tuple:
        bits = self.rng_state["state"]
        words = np.array([bits["state"] & _MASK, bits["state"] >> 64, bits["inc"] & _MASK,
                          bits["inc"] >> 64, self.rng_state["has_uint32"],
                          self.rng_state["uinteger"]], dtype=np.uint64)
        return (self.params, self.opt_state, self.best_params, self.key,
                np.array([self.epochs_done, self.best_epoch], dtype=np.int64),
                np.array([self.best_val], dtype=np.float64), words)

    def save(self, run_dir: str | Path) -> Path:
        return save_weights(Path(run_dir) / RESUME_FILE, self._tree())

    @classmethod
    def load(cls, run_dir: str | Path, like: ResumeState) -> ResumeState:
        """Load into the structure of ``like`` (a state built from the fresh predictor)."""
        params, opt_state, best_params, key, counters, best, words = load_weights(
            Path(run_dir) / RESUME_FILE, like._tree())
        w = [int(v) for v in np.asarray(words)]
        rng_state = {"bit_generator": "PCG64",
                     "state": {"state": w[0] | (w[1] << 64), "inc": w[2] | (w[3] << 64)},
                     "has_uint32": w[4], "uinteger": w[5]}
        return cls(params, opt_state, best_params, key, int(counters[0]), int(counters[1]),
                   float(best[0]), rng_state)


_MASK = (1 << 64) - 1
