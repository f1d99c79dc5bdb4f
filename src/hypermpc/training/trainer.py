"""The training loop: mini-batches, validation-based model selection, checkpoints, resume.

The numerical step is :func:`hypermpc.training.core.make_train_step`; this module adds the
epoch loop and the effects (progress bar, files). The long-horizon validation error (the
paper's metric, no regulariser, no noise) selects the best epoch.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from hypermpc._io import atomic_write_json
from hypermpc.data import Windows
from hypermpc.predictors import Predictor, PredictorSpec
from hypermpc.predictors.specs import float_dtype
from hypermpc.training import checkpoint as ckpt
from hypermpc.training.core import (
    Batch,
    make_eval_fn,
    make_optimizer,
    make_train_step,
    parameter_basis,
    partition,
)

__all__ = ["TrainConfig", "TrainResult", "TrainingDiverged", "to_batch", "fit",
           "evaluate_windows"]


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings shared by every predictor of a preset.

    Attributes:
        epochs: passes over the training windows.
        lr: AdamW learning rate (paper: 5e-4).
        weight_decay: AdamW decoupled weight decay on weight matrices.
        clip: gradient clipping threshold (reference code: global norm 5e-4).
        clip_mode: ``"global_norm"`` (default), ``"value"`` (as the paper words it), ``"none"``.
        steps_per_epoch: cap on mini-batches per epoch (None: all windows).
        val_batch: windows per validation batch.
        lr_schedule: ``"constant"`` (the paper) or ``"cosine"`` decay over all steps.
        seed: seed of initialisation, shuffling and noise.
        time_budget_s: stop after the epoch that exceeds this wall time (None: no limit).
    """

    epochs: int
    lr: float = 5e-4
    weight_decay: float = 0.01
    clip: float = 5e-4
    clip_mode: str = "global_norm"
    steps_per_epoch: int | None = None
    val_batch: int = 256
    lr_schedule: str = "constant"
    seed: int = 0
    time_budget_s: float | None = None

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.clip_mode not in ("global_norm", "value", "none"):
            raise ValueError(f"clip_mode must be global_norm, value or none, got {self.clip_mode}")


class TrainingDiverged(RuntimeError):
    """The loss became NaN/inf; the best checkpoint so far is kept."""


@dataclass
class TrainResult:
    """Outcome of :func:`fit`."""

    predictor: Predictor
    best_epoch: int
    best_val_error: float
    history: list[dict] = field(default_factory=list)
    stopped: str = "completed"
    train_seconds: float = 0.0


def to_batch(windows: Windows, dtype=jnp.float32) -> Batch:
    """Move windows to the device in ``dtype`` (the predictor's, see ``float_dtype``)."""
    return Batch(*(jnp.asarray(a, dtype) for a in (
        windows.history_states, windows.history_controls, windows.controls, windows.states)))


def evaluate_windows(predictor: Predictor, data: Batch, *, dt: float, weights: np.ndarray,
                     batch_size: int = 256, eval_fn=None):
    """Long-horizon errors of every window (no noise).

    Returns:
        ``(errors [N], predicted states [N, H, nx], theta [N, 2H - 1 or 1, P])`` as numpy
        (one row of θ for predictors that are constant over the horizon).
    """
    n, horizon = data.states.shape[0], data.states.shape[1]
    if eval_fn is None:
        eval_fn = make_eval_fn(basis=parameter_basis(predictor.n_control_points, horizon - 1),
                               dt=dt, n_steps=horizon - 1, weights=weights)
    errors, states, thetas = [], [], []
    for start in range(0, n, batch_size):
        idx = np.arange(start, start + batch_size)
        valid = idx < n
        batch = data.take(jnp.asarray(np.where(valid, idx, n - 1)))  # pad: fixed shapes
        err, pred, theta = eval_fn(predictor, batch)
        errors.append(np.asarray(err)[valid])
        states.append(np.asarray(pred)[valid])
        thetas.append(np.asarray(theta)[valid])
    return np.concatenate(errors), np.concatenate(states), np.concatenate(thetas)


def fit(predictor: Predictor, spec: PredictorSpec, config: TrainConfig, train: Windows,
        val: Windows, *, dt: float, weights: np.ndarray, run_dir: str | Path | None = None,
        run_config: dict | None = None, resume: bool = False,
        progress: Callable | None = None, on_epoch: Callable[[dict], None] | None = None
        ) -> TrainResult:
    """Train ``predictor`` and return the epoch with the lowest validation error.

    Args:
        predictor: the initial module (from :func:`hypermpc.predictors.build_predictor`).
        spec: its spec (mode, batch size, n_reg).
        config: optimisation settings.
        train, val: windows; the horizon of ``val`` is the long validation horizon.
        dt: sample time (s).
        weights: ``[nx]`` state weights of the loss.
        run_dir: where to write checkpoints (None: nothing is written).
        run_config: the JSON config stored beside the weights (see ``checkpoint``).
        resume: continue from ``run_dir/resume.eqx`` if it exists.
        progress: ``progress(total_steps)`` returning an object with ``update(n)``,
            ``set_postfix(**kw)`` and ``close()`` (e.g. ``tqdm``), or None.
        on_epoch: called with each epoch's record (epoch, train_loss, val_error,
            best_val_error, elapsed_s), e.g. to print a line per epoch.

    Raises:
        TrainingDiverged: if the training loss is NaN/inf; the best checkpoint is kept in
            ``run_dir`` and the exception carries the :class:`TrainResult` so far.
    """
    run_dir = Path(run_dir) if run_dir is not None else None
    horizon = train.states.shape[1]
    n_steps = 1 if spec.mode == "single" else horizon - 1
    basis = parameter_basis(predictor.n_control_points, horizon - 1)
    dtype = float_dtype(predictor)
    train_data, val_data = to_batch(train, dtype), to_batch(val, dtype)
    n_train = len(train)
    batch_size = min(spec.batch_size, n_train)
    steps = n_train // batch_size  # drop the last partial batch (fixed shapes, one compile)
    if config.steps_per_epoch is not None:
        steps = min(steps, config.steps_per_epoch)
    optimizer = make_optimizer(config.lr, config.weight_decay, config.clip, config.clip_mode,
                               config.lr_schedule, total_steps=steps * config.epochs)
    step = make_train_step(optimizer, basis=basis, dt=dt, n_steps=n_steps, weights=weights,
                           n_reg=spec.n_reg)
    eval_fn = make_eval_fn(basis=parameter_basis(predictor.n_control_points,
                                                 val.states.shape[1] - 1),
                           dt=dt, n_steps=val.states.shape[1] - 1, weights=weights)

    params, static = partition(predictor)
    opt_state = optimizer.init(params)
    key = jax.random.PRNGKey(config.seed)
    rng = np.random.default_rng(config.seed)
    best_params, best_val, best_epoch, start_epoch = params, math.inf, -1, 0
    history: list[dict] = []
    if resume and run_dir is not None and (run_dir / ckpt.RESUME_FILE).exists():
        state = ckpt.load_weights(run_dir / ckpt.RESUME_FILE,
                                  (params, opt_state, best_params, key))
        params, opt_state, best_params, key = state
        meta = _read_history(run_dir)
        history = meta["history"]
        best_val, best_epoch = meta["best_val_error"], meta["best_epoch"]
        start_epoch = len(history)
        rng = np.random.default_rng([config.seed, start_epoch])
    if run_dir is not None and run_config is not None:
        ckpt.write_config(run_dir, run_config)

    bar = progress(steps * (config.epochs - start_epoch)) if progress else None
    t0 = time.perf_counter()
    stopped = "completed"
    try:
        for epoch in range(start_epoch, config.epochs):
            order = rng.permutation(n_train)[: steps * batch_size].reshape(steps, batch_size)
            losses = []
            for b in range(steps):
                key, sub = jax.random.split(key)
                params, opt_state, metrics = step(params, static, opt_state,
                                                  train_data.take(jnp.asarray(order[b])), sub)
                loss = float(metrics["loss"])
                losses.append(loss)
                if not math.isfinite(loss):
                    stopped = f"diverged at epoch {epoch}, step {b} (loss {loss})"
                    break
                if bar is not None:
                    bar.update(1)
                    if b % 10 == 0:
                        bar.set_postfix(epoch=epoch, loss=f"{loss:.4g}",
                                        best_val=f"{best_val:.4g}", refresh=False)
            if stopped != "completed":
                break
            current = eqx.combine(params, static)
            val_err, _, _ = evaluate_windows(current, val_data, dt=dt, weights=weights,
                                             batch_size=config.val_batch, eval_fn=eval_fn)
            val_error = float(np.mean(val_err))
            record = {"epoch": epoch, "train_loss": float(np.mean(losses)),
                      "val_error": val_error, "elapsed_s": time.perf_counter() - t0}
            history.append(record)
            if math.isfinite(val_error) and val_error < best_val:
                best_val, best_epoch, best_params = val_error, epoch, params
                if run_dir is not None:
                    ckpt.save_weights(run_dir / ckpt.BEST_FILE, eqx.combine(best_params, static))
            if on_epoch is not None:
                on_epoch({**record, "best_val_error": best_val, "epochs": config.epochs})
            if run_dir is not None:
                ckpt.save_weights(run_dir / ckpt.RESUME_FILE,
                                  (params, opt_state, best_params, key))
                _write_history(run_dir, history, best_val, best_epoch, stopped)
            if config.time_budget_s is not None and \
                    time.perf_counter() - t0 > config.time_budget_s:
                stopped = f"time budget of {config.time_budget_s:.0f} s reached after epoch {epoch}"
                break
    finally:
        if bar is not None:
            bar.close()
    if best_epoch < 0:  # diverged before the first validation: keep the initial weights
        best_params = params if stopped == "completed" else partition(predictor)[0]
        if run_dir is not None:
            ckpt.save_weights(run_dir / ckpt.BEST_FILE, eqx.combine(best_params, static))
    if run_dir is not None:
        _write_history(run_dir, history, best_val, best_epoch, stopped)
    result = TrainResult(eqx.combine(best_params, static), best_epoch, best_val, history,
                         stopped, time.perf_counter() - t0)
    if stopped.startswith("diverged"):
        err = TrainingDiverged(
            f"training of {spec.name!r} stopped: the loss {stopped}. The best checkpoint "
            f"(epoch {best_epoch}, validation error {best_val:.4g}) is kept"
            + (f" in {run_dir}" if run_dir else "")
            + ". Try a smaller learning rate (--lr) or a tighter gradient clip.")
        err.result = result
        raise err
    return result


def _write_history(run_dir: Path, history, best_val, best_epoch, stopped) -> None:
    atomic_write_json(run_dir / ckpt.HISTORY_FILE, {
        "best_epoch": best_epoch, "best_val_error": best_val, "stopped": stopped,
        "history": history})


def _read_history(run_dir: Path) -> dict:
    return json.loads((run_dir / ckpt.HISTORY_FILE).read_text())
