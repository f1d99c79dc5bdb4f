"""The training loop: mini-batches, validation-based model selection, checkpoints, resume.

The numerical steps are :func:`hypermpc.training.core.make_train_epoch` (one jitted call
per epoch); this module adds the epoch loop and the effects (progress bar, files). The
long-horizon validation error (the paper's metric, no regulariser, no noise) selects the
best epoch.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.data import Windows
from hypermpc.errors import HyperMPCError
from hypermpc.predictors import Predictor, PredictorSpec
from hypermpc.predictors.specs import float_dtype
from hypermpc.training.checkpoint import (
    BEST_FILE,
    RESUME_FILE,
    CheckpointError,
    ResumeState,
    RunHistory,
    RunStatus,
    save_weights,
)
from hypermpc.training.config import TrainConfig
from hypermpc.training.core import (
    Batch,
    make_eval_fn,
    make_optimizer,
    make_train_epoch,
    parameter_basis,
    partition,
)
from hypermpc.training.run_config import RunConfig

__all__ = ["TrainConfig", "TrainResult", "TrainingDiverged", "to_batch", "fit",
           "evaluate_windows"]


class TrainingDiverged(HyperMPCError, RuntimeError):
    """The loss became NaN/inf; the best checkpoint so far is kept.

    Raised by :func:`fit` at the step whose loss is not finite. Not a mistake in the input
    (so not a :class:`~hypermpc.errors.UserError`) but an outcome of the optimisation; the
    message says where it happened and what to try (a smaller learning rate, a tighter
    gradient clip, or checking the data or the model). The command line prints it as one
    line and exits with 3.
    """


@dataclass
class TrainResult:
    """Outcome of :func:`fit`.

    Attributes:
        predictor: the module with the validation-selected weights.
        best_epoch: their epoch (−1: no epoch improved on the initial weights).
        best_val_error: their validation error.
        history: per-epoch records.
        status: ``COMPLETED``, ``INTERRUPTED`` or ``DIVERGED`` (a :class:`RunStatus`, see
            :mod:`hypermpc.training.checkpoint`).
        reason: why it stopped early (empty when completed).
        train_seconds: wall time of this call.
    """

    predictor: Predictor
    best_epoch: int
    best_val_error: float
    history: list[dict] = field(default_factory=list)
    status: RunStatus = RunStatus.COMPLETED
    reason: str = ""
    train_seconds: float = 0.0

    @property
    def description(self) -> str:
        """``completed`` or ``<status>: <reason>``."""
        return str(self.status) if not self.reason else f"{self.status}: {self.reason}"


def to_batch(windows: Windows, dtype=jnp.float32) -> Batch:
    """Move windows to the device in ``dtype`` (the predictor's, see ``float_dtype``)."""
    return Batch(*(jnp.asarray(a, dtype) for a in (
        windows.history_states, windows.history_controls, windows.controls, windows.states)))


def evaluate_windows(predictor: Predictor, data: Batch, *, dt: float, weights: np.ndarray,
                     batch_size: int = 256, eval_fn=None, keep: bool = True,
                     columns: tuple[int, ...] | None = None):
    """Long-horizon errors of every window (no noise).

    Args:
        keep: also return the predicted states and θ (False: errors only, e.g. validation).
        columns: the parameters of θ returned (default all; see ``make_eval_fn``).

    Returns:
        ``(errors [N], predicted states [N, H, nx], theta [N, 2H - 1 or 1, P])`` as numpy
        (one row of θ for predictors that are constant over the horizon); the last two are
        None without ``keep``.
    """
    n, horizon = data.states.shape[0], data.states.shape[1]
    if eval_fn is None:
        eval_fn = make_eval_fn(basis=parameter_basis(predictor.n_control_points, horizon - 1),
                               dt=dt, n_steps=horizon - 1, weights=weights, columns=columns)
    errors, states, thetas = [], [], []
    for start in range(0, n, batch_size):
        idx = np.arange(start, start + batch_size)
        valid = idx < n
        batch = data.take(jnp.asarray(np.where(valid, idx, n - 1)))  # pad: fixed shapes
        err, pred, theta = eval_fn(predictor, batch)
        errors.append(np.asarray(err)[valid])
        if keep:
            states.append(np.asarray(pred)[valid])
            thetas.append(np.asarray(theta)[valid])
    if not keep:
        return np.concatenate(errors), None, None
    return np.concatenate(errors), np.concatenate(states), np.concatenate(thetas)


def _model_nan(predictor: Predictor, train: Windows) -> str:
    """Why a divergence is the model's, or "" when its dynamics are finite at the start.

    Evaluates the model's dynamics at the initial parameters (θ_const) on the first
    training window's initial state and control: NaN/inf there is not the optimiser's doing.
    """
    model = predictor.model
    x0, u0 = train.states[0, 0], train.controls[0, 0]
    with np.errstate(all="ignore"):
        xdot = np.asarray(model.f_jax(jnp.asarray(x0), jnp.asarray(u0),
                                      jnp.asarray(predictor.theta_const)))
    if np.isfinite(xdot).all():
        return ""
    theta = np.asarray(predictor.theta_const)
    shown = (f"{dict(zip(model.parameter_names, theta.tolist(), strict=True))}"
             if theta.size <= 12 else f"({theta.size} values)")
    return (f"The model {model.name!r} itself gives a non-finite derivative {xdot.tolist()} at "
            f"its initial parameters {shown} on the first training window's state "
            f"{np.asarray(x0).tolist()} and control {np.asarray(u0).tolist()}: check the "
            "model's dynamics (a division by zero, a log or sqrt of a negative number), not "
            "the optimiser's settings.")


def fit(predictor: Predictor, spec: PredictorSpec, config: TrainConfig, train: Windows,
        val: Windows, *, dt: float, weights: np.ndarray, run_dir: str | Path | None = None,
        run_config: RunConfig | None = None, resume: bool = False,
        progress: Callable | None = None, on_epoch: Callable[[dict], None] | None = None
        ) -> TrainResult:
    """Train ``predictor`` and return the epoch with the lowest validation error.

    After every epoch the run directory gets (in this order) ``best.eqx`` if the epoch
    improved, ``history.json`` and ``resume.eqx``; a run killed at any point and resumed
    repeats the epochs after its last ``resume.eqx`` exactly (the shuffling generator's
    state and the PRNG key are part of it), so it ends bit for bit where the uninterrupted
    run would have.

    Args:
        predictor: the initial module (from :func:`hypermpc.predictors.build_predictor`).
        spec: its spec (mode, batch size, n_reg).
        config: optimisation settings.
        train, val: windows; the horizon of ``val`` is the long validation horizon.
        dt: sample time (s).
        weights: ``[nx]`` state weights of the loss.
        run_dir: where to write checkpoints (None: nothing is written).
        run_config: the configuration stored beside the weights.
        resume: continue from ``run_dir/resume.eqx`` if it exists.
        progress: ``progress(total_steps)`` returning an object with ``update(n)``,
            ``set_postfix(**kw)`` and ``close()`` (e.g. ``tqdm``), or None.
        on_epoch: called with each epoch's record (epoch, train_loss, val_error,
            best_val_error, elapsed_s), e.g. to print a line per epoch.

    Raises:
        TrainingDiverged: if the training loss is NaN/inf; the best checkpoint is kept in
            ``run_dir`` and the exception carries the :class:`TrainResult` so far.
        KeyboardInterrupt: passed on after the run is marked ``interrupted``.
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
    if not jax.tree_util.tree_leaves(partition(predictor, config.freeze_theta_const)[0]):
        # nothing to train (the observer): one epoch of one step, for its validation error
        config, steps = replace(config, epochs=1), 1
    optimizer = make_optimizer(config.lr, config.weight_decay, config.clip, config.clip_mode,
                               config.lr_schedule, total_steps=steps * config.epochs)
    train_epoch = make_train_epoch(optimizer, basis=basis, dt=dt, n_steps=n_steps,
                                   weights=weights, n_reg=spec.n_reg)
    eval_fn = make_eval_fn(basis=parameter_basis(predictor.n_control_points,
                                                 val.states.shape[1] - 1),
                           dt=dt, n_steps=val.states.shape[1] - 1, weights=weights)

    params, static = partition(predictor, config.freeze_theta_const)
    opt_state = optimizer.init(params)
    key = jax.random.PRNGKey(config.seed)
    rng = np.random.default_rng(config.seed)
    best_params, best_val, best_epoch, start_epoch = params, math.inf, -1, 0
    history: list[dict] = []
    if resume and run_dir is not None and (run_dir / RESUME_FILE).exists():
        state = ResumeState.load(run_dir, ResumeState(params, opt_state, best_params, key, 0,
                                                      -1, math.inf, rng.bit_generator.state))
        params, opt_state, best_params, key = (state.params, state.opt_state,
                                               state.best_params, state.key)
        best_val, best_epoch, start_epoch = state.best_val, state.best_epoch, state.epochs_done
        rng.bit_generator.state = state.rng_state
        # history.json is written before resume.eqx: it may hold one epoch more, which is
        # repeated now
        history = RunHistory.read(run_dir).history[:start_epoch]
        if len(history) != start_epoch:
            raise CheckpointError(f"{run_dir}: resume.eqx is at epoch {start_epoch} but "
                                  f"history.json has {len(history)} epochs; the run directory "
                                  "was changed by hand — retrain it")
    if run_dir is not None and run_config is not None:
        run_config.write(run_dir)

    initial_val = None
    if resume and run_dir is not None and start_epoch > 0:
        initial_val = RunHistory.read(run_dir).initial_val_error
    elif run_dir is not None:  # for the record only: selection never returns these weights
        err, _, _ = evaluate_windows(predictor, val_data, dt=dt, weights=weights,
                                     batch_size=config.val_batch, eval_fn=eval_fn, keep=False)
        initial_val = float(np.mean(err)) if np.isfinite(np.mean(err)) else None

    def record(status: RunStatus, reason: str = "") -> None:
        if run_dir is not None:
            RunHistory(status, config.epochs, reason, best_epoch,
                       best_val if math.isfinite(best_val) else None, initial_val,
                       history).write(run_dir)

    bar = progress(steps * (config.epochs - start_epoch)) if progress else None
    t0 = time.perf_counter()
    status, reason = RunStatus.COMPLETED, ""
    if start_epoch < config.epochs:
        record(RunStatus.RUNNING)
    try:
        for epoch in range(start_epoch, config.epochs):
            order = rng.permutation(n_train)[: steps * batch_size].reshape(steps, batch_size)
            params, opt_state, key, metrics = train_epoch(params, static, opt_state, train_data,
                                                          jnp.asarray(order), key)
            losses = np.asarray(metrics["loss"], dtype=np.float64)
            bad = np.flatnonzero(~np.isfinite(losses))
            if bad.size:
                status = RunStatus.DIVERGED
                reason = f"loss {losses[bad[0]]} at epoch {epoch}, step {bad[0]}"
            if bar is not None:
                bar.update(steps)
                bar.set_postfix(epoch=epoch, loss=f"{losses[-1]:.4g}",
                                best_val=f"{best_val:.4g}", refresh=False)
            if status is not RunStatus.COMPLETED:
                break
            current = eqx.combine(params, static)
            val_err, _, _ = evaluate_windows(current, val_data, dt=dt, weights=weights,
                                             batch_size=config.val_batch, eval_fn=eval_fn,
                                             keep=False)
            val_error = float(np.mean(val_err))
            history.append({"epoch": epoch, "train_loss": float(np.mean(losses)),
                            "val_error": val_error, "elapsed_s": time.perf_counter() - t0})
            if math.isfinite(val_error) and val_error < best_val:
                best_val, best_epoch, best_params = val_error, epoch, params
                if run_dir is not None:
                    save_weights(run_dir / BEST_FILE, eqx.combine(best_params, static))
            if on_epoch is not None:
                on_epoch({**history[-1], "best_val_error": best_val, "epochs": config.epochs})
            if run_dir is not None:
                record(RunStatus.RUNNING if epoch + 1 < config.epochs else RunStatus.COMPLETED)
                ResumeState(params, opt_state, best_params, key, epoch + 1, best_epoch,
                            best_val, rng.bit_generator.state).save(run_dir)
            if config.time_budget_s is not None and epoch + 1 < config.epochs and \
                    time.perf_counter() - t0 > config.time_budget_s:
                status = RunStatus.INTERRUPTED
                reason = (f"time budget of {config.time_budget_s:.0f} s reached after epoch "
                          f"{epoch}")
                break
    except BaseException as exc:
        record(RunStatus.INTERRUPTED, f"{type(exc).__name__} during epoch {len(history)}")
        raise
    finally:
        if bar is not None:
            bar.close()
    if best_epoch < 0:  # diverged before the first validation: keep the initial weights
        best_params = (params if status is RunStatus.COMPLETED
                       else partition(predictor, config.freeze_theta_const)[0])
        if run_dir is not None:
            save_weights(run_dir / BEST_FILE, eqx.combine(best_params, static))
    record(status, reason)
    result = TrainResult(eqx.combine(best_params, static), best_epoch, best_val, history,
                         status, reason, time.perf_counter() - t0)
    if status is RunStatus.DIVERGED:
        advice = _model_nan(predictor, train)
        err = TrainingDiverged(
            f"training of {spec.name!r} diverged: {reason}. The best checkpoint "
            f"(epoch {best_epoch}, validation error {best_val:.4g}) is kept"
            + (f" in {run_dir}" if run_dir else "")
            + (f". {advice}" if advice else ". Try a smaller learning rate or a tighter "
               "gradient clip (preset settings), or check the data for implausible values."))
        err.result = result
        raise err
    return result
