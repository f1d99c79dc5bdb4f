"""Pure training and prediction functions: rollouts of predicted parameter trajectories,
the weighted long-horizon error, and the jitted training step.

Shapes: ``B`` windows, ``T_o`` history samples, ``H`` horizon samples (states including the
initial one), ``K = H - 1`` RK4 steps, ``n`` control points, ``P`` parameters.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from hypermpc.bspline import basis_matrix
from hypermpc.errors import ConfigError
from hypermpc.integrate import rollout_batch
from hypermpc.predictors import Predictor, trainable_filter

__all__ = [
    "Batch",
    "parameter_basis",
    "predict_batch",
    "window_errors",
    "make_optimizer",
    "make_train_step",
    "make_train_epoch",
    "make_eval_fn",
    "partition",
]


class Batch(NamedTuple):
    """A mini-batch of windows (float32 on device)."""

    history_states: jax.Array  # [B, T_o, nx]
    history_controls: jax.Array  # [B, T_o, nu]
    controls: jax.Array  # [B, H, nu]
    states: jax.Array  # [B, H, nx]; states[:, 0] is the rollout's initial state

    def take(self, idx) -> Batch:
        return Batch(*(a[idx] for a in self))


def parameter_basis(n_control_points: int, n_steps: int) -> np.ndarray:
    """Basis ``[2K + 1, n]`` sampling a parameter spline at the rollout's half steps."""
    return basis_matrix(n_control_points, np.linspace(0.0, 1.0, 2 * n_steps + 1))


def predict_batch(predictor: Predictor, batch: Batch, basis: jax.Array, dt: float,
                  n_steps: int, *, key: jax.Array | None = None, training: bool = False,
                  unroll: int = 1, with_theta: bool = True,
                  columns: tuple[int, ...] | None = None):
    """Predict states over ``n_steps`` RK4 steps for every window of a batch.

    The predictor's shared parameters (θ_const of everything that does not vary) enter the
    rollout once for the whole batch; only the varying ones are evaluated per window at the
    half steps (:func:`hypermpc.integrate.rollout_batch`).

    Args:
        predictor: any predictor.
        batch: windows.
        basis: ``[2K_full + 1, n]`` half-step basis over the full horizon; the first
            ``2·n_steps + 1`` rows are used (single-step training uses ``n_steps = 1``).
        dt: sample time (s).
        n_steps: number of RK4 steps to roll out.
        key: PRNG key (training noise).
        training: enables training-only behaviour (σ_robust noise).
        unroll: ``lax.scan`` unroll factor of the rollout.
        with_theta: also return the parameters at the half steps (evaluation, figures).
        columns: the parameters of that θ returned (default all).

    Returns:
        ``(states [B, n_steps + 1, nx], deviation [B, n, ·], theta)`` with ``theta`` the
        half-step parameters ``[B, 2·n_steps + 1, P]``, or ``[B, 1, P]`` for predictors
        whose parameters do not vary (constant over the horizon), or None without
        ``with_theta``.
    """
    dt = float(dt)  # a NumPy float64 would promote float32 states under x64
    n_batch = batch.states.shape[0]
    keys = (jax.random.split(key, n_batch) if key is not None
            else jnp.zeros((n_batch, 2), jnp.uint32))
    varying = tuple(predictor.varying)
    shared = predictor.theta_const

    def one(hs, hc, pc, k):
        return predictor.varying_points(hs, hc, pc, key=k if key is not None else None,
                                        training=training)

    points, deviation = jax.vmap(one)(batch.history_states, batch.history_controls,
                                      batch.controls, keys)
    rows = None
    if varying:  # [2K + 1, B, V], time-major as the rollout scans
        rows = jnp.einsum("hn,bnv->hbv", basis[: 2 * n_steps + 1], points)
    controls = jnp.swapaxes(batch.controls[:, :n_steps], 0, 1)
    states = rollout_batch(predictor.model.f_jax, batch.states[:, 0], controls, shared, rows,
                           varying, dt, unroll=unroll)
    theta = None
    if with_theta:
        picked = np.arange(shared.shape[0]) if columns is None else np.asarray(columns)
        dtype = shared.dtype if rows is None else jnp.result_type(shared, rows)
        base = jnp.broadcast_to(shared[picked].astype(dtype), (
            n_batch, 1 if rows is None else rows.shape[0], picked.size))
        theta = base
        if rows is not None:
            where = [(k, varying.index(c)) for k, c in enumerate(picked.tolist())
                     if c in varying]
            if where:
                cols, src = (np.asarray(v) for v in zip(*where, strict=True))
                theta = base.at[:, :, cols].set(
                    jnp.swapaxes(rows, 0, 1)[:, :, src].astype(dtype))
    return states, deviation, theta


def window_errors(predicted: jax.Array, target: jax.Array, weights: jax.Array) -> jax.Array:
    """The paper's per-window error: ``mean_{t, s} w_s (x̂ - x)²`` (t = 0 included).

    Args:
        predicted, target: ``[B, T, nx]``.
        weights: ``[nx]`` state weights (zero-weight states still count in the mean).

    Returns:
        ``[B]``.
    """
    return jnp.mean(weights * (predicted - target) ** 2, axis=(1, 2))


def make_optimizer(lr: float, weight_decay: float, clip: float, clip_mode: str,
                   schedule: str = "constant", total_steps: int | None = None,
                   final_lr_fraction: float = 0.02) -> optax.GradientTransformation:
    """AdamW with gradient clipping (global norm, or by value as the paper words it).

    Weight decay applies to weight matrices only (arrays with ndim >= 2), not to biases or
    to the parameter vectors θ (unlike the reference code, which also decays log θ).
    ``schedule="cosine"`` decays the learning rate from ``lr`` to
    ``final_lr_fraction · lr`` over ``total_steps`` (used by the short presets).
    """
    if schedule == "cosine":
        if not total_steps:
            raise ValueError("a cosine schedule needs total_steps")
        lr = optax.cosine_decay_schedule(lr, total_steps, alpha=final_lr_fraction)
    elif schedule != "constant":
        raise ValueError(f"schedule must be 'constant' or 'cosine', got {schedule!r}")
    if clip_mode == "global_norm":
        clipper = optax.clip_by_global_norm(clip)
    elif clip_mode == "value":
        clipper = optax.clip(clip)
    elif clip_mode == "none":
        clipper = optax.identity()
    else:
        raise ValueError(f"clip_mode must be 'global_norm', 'value' or 'none', got {clip_mode!r}")
    decay_mask = lambda params: jax.tree_util.tree_map(  # noqa: E731
        lambda p: p is not None and getattr(p, "ndim", 0) >= 2, params)
    return optax.chain(clipper, optax.adamw(lr, weight_decay=weight_decay, mask=decay_mask))


def _global_norm(tree) -> jax.Array:
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.sqrt(sum(jnp.sum(jnp.square(leaf)) for leaf in leaves))


def _update_fn(optimizer: optax.GradientTransformation, *, basis: np.ndarray, dt: float,
               n_steps: int, weights: np.ndarray, n_reg: float, unroll: int):
    """The un-jitted step ``(params, static, opt_state, batch, key) -> (params, opt_state,
    metrics)`` that :func:`make_train_step` and :func:`make_train_epoch` compile."""
    basis = np.asarray(basis)
    weights = np.asarray(weights)

    def loss_fn(params, static, batch, key):
        predictor = eqx.combine(params, static)
        dtype = batch.states.dtype  # constants follow the data (float32 or float64)
        basis_, weights_ = jnp.asarray(basis, dtype), jnp.asarray(weights, dtype)
        pred, dev, _ = predict_batch(predictor, batch, basis_, dt, n_steps, key=key,
                                     training=True, unroll=unroll, with_theta=False)
        mse = jnp.mean(window_errors(pred, batch.states[:, : n_steps + 1], weights_))
        reg = n_reg * jnp.mean(jnp.abs(dev))
        return mse + reg, (mse, reg)

    def update(params, static, opt_state, batch, key):
        (loss, (mse, reg)), grads = eqx.filter_value_and_grad(loss_fn, has_aux=True)(
            params, static, batch, key)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = eqx.apply_updates(params, updates)
        return params, opt_state, {"loss": loss, "mse": mse, "reg": reg,
                                   "grad_norm": _global_norm(grads)}

    return update


def make_train_step(optimizer: optax.GradientTransformation, *, basis: np.ndarray, dt: float,
                    n_steps: int, weights: np.ndarray, n_reg: float, unroll: int = 1):
    """The jitted step ``(params, static, opt_state, batch, key) -> (params, opt_state, metrics)``.

    ``params``/``static`` are the two halves of ``eqx.partition(predictor,
    trainable_filter(predictor))``. The loss is the weighted MSE over the first
    ``n_steps + 1`` states plus ``n_reg · mean|deviation|`` (the L1 penalty of HyperPM's
    deviations, paper Sec. 3). :func:`make_train_epoch` runs many of these steps per call.
    """
    return eqx.filter_jit(_update_fn(optimizer, basis=basis, dt=dt, n_steps=n_steps,
                                     weights=weights, n_reg=n_reg, unroll=unroll))


def make_train_epoch(optimizer: optax.GradientTransformation, *, basis: np.ndarray, dt: float,
                     n_steps: int, weights: np.ndarray, n_reg: float, unroll: int = 1):
    """Jitted ``(params, static, opt_state, data, order, key) -> (params, opt_state, key,
    metrics)``: ``S`` training steps in one call, under ``lax.scan``.

    Step ``s`` trains on the windows ``data[order[s]]`` (``order [S, batch]``) with the key
    ``split(key)[1]`` of the chain ``key, sub = split(key)`` — the same sequence of steps as
    :func:`make_train_step` called ``S`` times. One call per epoch instead of one per step
    removes the per-call dispatch (flattening the predictor's pytree, transfers), which
    costs as much as the arithmetic of a small step on a CPU. ``metrics`` hold ``[S]``
    arrays; the last key is returned to continue the chain.
    """
    update = _update_fn(optimizer, basis=basis, dt=dt, n_steps=n_steps, weights=weights,
                        n_reg=n_reg, unroll=unroll)

    @eqx.filter_jit
    def epoch(params, static, opt_state, data: Batch, order: jax.Array, key: jax.Array):
        def body(carry, idx):
            params, opt_state, key = carry
            key, sub = jax.random.split(key)
            params, opt_state, metrics = update(params, static, opt_state, data.take(idx), sub)
            return (params, opt_state, key), metrics

        (params, opt_state, key), metrics = jax.lax.scan(body, (params, opt_state, key), order)
        return params, opt_state, key, metrics

    return epoch


def make_eval_fn(*, basis: np.ndarray, dt: float, n_steps: int, weights: np.ndarray,
                 columns: tuple[int, ...] | None = None):
    """Jitted ``(predictor, batch) -> (window errors [B], states [B, H, nx], theta_half)``.

    ``columns``: the parameters of ``theta_half`` returned (default all; a residual model's
    hundreds of network weights are constant and would only fill the memory).
    """
    basis = np.asarray(basis)
    weights = np.asarray(weights)

    @eqx.filter_jit
    def evaluate(predictor, batch):
        dtype = batch.states.dtype
        pred, _, theta_half = predict_batch(predictor, batch, jnp.asarray(basis, dtype), dt,
                                            n_steps, columns=columns)
        errors = window_errors(pred, batch.states[:, : n_steps + 1], jnp.asarray(weights, dtype))
        return errors, pred, theta_half

    return evaluate


def partition(predictor: Predictor, freeze_theta_const: bool = False):
    """Split a predictor into trainable arrays and the rest (with ``freeze_theta_const``,
    its :attr:`~hypermpc.predictors.Predictor.theta_const` among the rest).

    Raises:
        ConfigError: ``freeze_theta_const`` for a predictor whose θ_const is not an array
            of its own.
    """
    spec = trainable_filter(predictor)
    if freeze_theta_const:
        name = type(predictor).theta_const_field
        if name is None:
            raise ConfigError(f"freeze_theta_const: {type(predictor).__name__} has no "
                              "trained θ_const to hold")
        spec = eqx.tree_at(lambda tree: getattr(tree, name), spec, False)
    return eqx.partition(predictor, spec)
