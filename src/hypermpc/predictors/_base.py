"""The one predictor interface and the pieces every predictor shares.

Every parameter predictor maps ``(history states, history controls, planned controls)`` to
the control points of a parameter trajectory over the horizon. Constant and
HyperDynamics predictors return one control point (a constant trajectory); HyperPM returns
``n``. Training, evaluation and MPC only call :meth:`Predictor.__call__` and evaluate the
returned control points with a basis matrix (:func:`hypermpc.bspline.basis_matrix`).
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.models import DynamicsModel

__all__ = [
    "full_points",
    "Frozen",
    "Predictor",
    "HistoryNormaliser",
    "GRUEncoder",
    "trainable_filter",
    "to_raw",
    "from_raw",
    "small_normal",
]


def full_points(theta_const: jax.Array, points: jax.Array, varying: tuple[int, ...]
                ) -> jax.Array:
    """Control points ``[n, P]``: ``points [n, V]`` in the ``varying`` columns, θ_const in
    the others (one row when nothing varies)."""
    n_params = theta_const.shape[0]
    if len(varying) == n_params:
        return points
    if not varying:
        return theta_const[None, :]
    rows = jnp.broadcast_to(theta_const, (points.shape[0], n_params))
    return rows.at[:, jnp.asarray(varying)].set(points)


class Frozen(eqx.Module):
    """An array that is part of a model but never trained (masks, fit matrices, scales)."""

    value: jax.Array

    def __init__(self, value):
        self.value = jnp.asarray(value)


def trainable_filter(module) -> object:
    """Pytree of bools: True for floating-point arrays that training may update."""
    return jax.tree_util.tree_map(
        lambda leaf: (not isinstance(leaf, Frozen)) and eqx.is_inexact_array(leaf),
        module,
        is_leaf=lambda leaf: isinstance(leaf, Frozen),
    )


def to_raw(theta: np.ndarray, positive: np.ndarray) -> np.ndarray:
    """Map parameters to the unconstrained space: ``log`` where positive."""
    theta = np.asarray(theta, dtype=float)
    if np.any(theta[positive] <= 0):
        bad = np.flatnonzero(positive & (theta <= 0))
        raise ValueError(f"positive parameters at indices {bad.tolist()} are <= 0: {theta[bad]}")
    return np.where(positive, np.log(np.where(positive, theta, 1.0)), theta)


def from_raw(raw: jax.Array, positive: jax.Array) -> jax.Array:
    """Inverse of :func:`to_raw`: ``exp`` where positive."""
    return jnp.where(positive, jnp.exp(raw), raw)


def small_normal(key, shape, std: float = 1e-3) -> jax.Array:
    """``N(0, std²)`` initialisation (the authors' code starts the last layers near zero)."""
    return std * jax.random.normal(key, shape)


class HistoryNormaliser(eqx.Module):
    """Turns raw history rows into network features (the paper's appendix B.3 for the pendulum).

    Angles become ``(sin, cos)``; other states and controls are divided by a per-channel
    scale (the maximum |value| of the training set, stored with the checkpoint); states
    whose ``Variable.feature`` is False are left out.

    With rates (``rate_index``, ``rate_scale``), the sample-to-sample increments of those
    states follow as further channels, each divided by its RMS over the training histories
    (the first row's increment is zero). A state scaled by its range hides its changes: a
    drone's velocity changes by a few hundredths of a m/s per sample under a rope's pull, a
    thousandth of its range, while the increment, scaled by its own size, is of order one.
    """

    angle_mask: tuple[bool, ...] = eqx.field(static=True)
    state_scale: Frozen
    control_scale: Frozen
    feature_mask: tuple[bool, ...] = eqx.field(static=True, default=())
    rate_index: tuple[int, ...] = eqx.field(static=True, default=())
    rate_scale: Frozen | None = None

    def __init__(self, angle_mask, state_scale, control_scale, feature_mask=None,
                 rate_index=(), rate_scale=None):
        self.angle_mask = tuple(bool(a) for a in angle_mask)
        self.state_scale = Frozen(np.asarray(state_scale, dtype=np.float32))
        self.control_scale = Frozen(np.asarray(control_scale, dtype=np.float32))
        self.feature_mask = (tuple(True for _ in self.angle_mask) if feature_mask is None
                             else tuple(bool(f) for f in feature_mask))
        self.rate_index = tuple(int(i) for i in rate_index)
        if self.rate_index and (rate_scale is None or len(rate_scale) != len(self.rate_index)):
            raise ValueError(f"rate_scale needs one scale per rate state {self.rate_index}, "
                             f"got {rate_scale}")
        self.rate_scale = (Frozen(np.asarray(rate_scale, dtype=np.float32))
                           if self.rate_index else None)

    @classmethod
    def fit(cls, model: DynamicsModel, states: np.ndarray, controls: np.ndarray, *,
            rates: bool = False) -> HistoryNormaliser:
        """Scales from training data: ``states [..., T, nx]``, ``controls [..., nu]``.

        ``rates``: add the increments of every non-angle state that is a feature."""
        states = np.asarray(states)
        s = np.abs(states).reshape(-1, model.nx).max(axis=0)
        c = np.abs(np.asarray(controls)).reshape(-1, model.nu).max(axis=0)
        angle = np.array([v.angle for v in model.states])
        s = np.where(angle, 1.0, s)
        index, scale = (), None
        if rates:
            index = tuple(i for i, v in enumerate(model.states) if v.feature and not v.angle)
            if states.ndim < 3 or states.shape[-2] < 2:
                raise ValueError("rates need histories of at least 2 samples "
                                 f"(states [..., T, nx]), got shape {states.shape}")
            steps = np.diff(states[..., list(index)], axis=-2).reshape(-1, len(index))
            rms = np.sqrt(np.mean(steps.astype(np.float64) ** 2, axis=0))
            scale = np.where(rms > 0, rms, 1.0)
        return cls(angle, np.where(s > 0, s, 1.0), np.where(c > 0, c, 1.0),
                   [v.feature for v in model.states], index, scale)

    @property
    def n_features(self) -> int:
        states = sum(2 if a else 1 for a, f in zip(self.angle_mask, self.feature_mask,
                                                   strict=True) if f)
        return states + len(self.rate_index) + self.control_scale.value.shape[0]

    def __call__(self, states: jax.Array, controls: jax.Array) -> jax.Array:
        """``states [T, nx]``, ``controls [T, nu]`` -> features ``[T, n_features]``."""
        feats = []
        scale = self.state_scale.value
        for i, is_angle in enumerate(self.angle_mask):
            if not self.feature_mask[i]:
                continue
            if is_angle:
                feats += [jnp.sin(states[:, i]), jnp.cos(states[:, i])]
            else:
                feats.append(states[:, i] / scale[i])
        cols = [jnp.stack(feats, axis=-1)]
        if self.rate_index:
            chosen = states[:, list(self.rate_index)]
            steps = jnp.concatenate([jnp.zeros_like(chosen[:1]), jnp.diff(chosen, axis=0)])
            cols.append(steps / self.rate_scale.value)
        return jnp.concatenate([*cols, controls / self.control_scale.value], axis=-1)

    def scale_controls(self, controls: jax.Array) -> jax.Array:
        return controls / self.control_scale.value


class GRUEncoder(eqx.Module):
    """One-layer GRU over the normalised history; returns the last hidden state ``[d_h]``.

    The gates are those of ``eqx.nn.GRUCell`` (whose parameters it holds); the input
    projection ``W_ih x_t + b`` is one matrix product for the whole history, outside the
    recurrence, so each of the ``T_o`` sequential steps computes only ``W_hh h``.
    """

    cell: eqx.nn.GRUCell

    def __init__(self, n_features: int, hidden_size: int, *, key):
        self.cell = eqx.nn.GRUCell(n_features, hidden_size, key=key)

    def __call__(self, features: jax.Array) -> jax.Array:
        cell = self.cell
        size = cell.hidden_size
        bias, bias_n = (cell.bias, cell.bias_n) if cell.use_bias else (0.0, 0.0)
        inputs = features @ cell.weight_ih.T + bias  # [T_o, 3 d_h]

        def body(h, igates):
            hgates = cell.weight_hh @ h
            reset = jax.nn.sigmoid(igates[:size] + hgates[:size])
            update = jax.nn.sigmoid(igates[size:2 * size] + hgates[size:2 * size])
            new = jnp.tanh(igates[2 * size:] + reset * (hgates[2 * size:] + bias_n))
            return new + update * (h - new), None

        dtype = jnp.result_type(features.dtype, cell.weight_hh.dtype)
        h, _ = jax.lax.scan(body, jnp.zeros((size,), dtype), inputs.astype(dtype))
        return h


class Predictor(eqx.Module):
    """Base class: ``(history, planned controls) -> parameter control points``.

    Subclasses have the static fields ``model`` (the dynamics model whose parameters they
    predict), ``n_control_points`` and ``varying`` (the indices of the parameters whose
    values may differ between windows or over the horizon; the others are
    :attr:`theta_const` for every window), and implement :meth:`varying_points` and
    :attr:`theta_const`. :meth:`__call__` assembles the full control points from both;
    training evaluates the two halves apart so that the shared parameters (e.g. a frozen
    residual network's weights) are not copied per window and half step.

    ``theta_const_field`` names the trainable array that holds :attr:`theta_const` (in the
    unconstrained space), None where it is not one (a network's output or fixed); training
    may hold it (``TrainConfig.freeze_theta_const``).
    """

    theta_const_field: ClassVar[str | None] = None

    @abc.abstractmethod
    def varying_points(self, history_states: jax.Array, history_controls: jax.Array,
                       planned_controls: jax.Array, *, key: jax.Array | None = None,
                       training: bool = False) -> tuple[jax.Array, jax.Array]:
        """The control points of the varying parameters only: ``([n, V], deviation)``.

        Same arguments as :meth:`__call__`; ``V = len(self.varying)`` (zero for constant
        predictors, whose control points are ``theta_const`` alone).
        """

    def __call__(self, history_states: jax.Array, history_controls: jax.Array,
                 planned_controls: jax.Array, *, key: jax.Array | None = None,
                 training: bool = False) -> tuple[jax.Array, jax.Array]:
        """Predict the parameter trajectory for one sample.

        Args:
            history_states: ``[T_o, nx]`` states at samples ``i - T_o … i - 1``.
            history_controls: ``[T_o, nu]`` controls at the same samples.
            planned_controls: ``[H, nu]`` planned controls at samples ``i … i + H - 1``
                (the dataset's controls in training, the shifted previous plan in MPC).
            key: PRNG key for training-time noise; unused in evaluation.
            training: True only inside the training step (enables σ_robust noise).

        Returns:
            ``(control_points [n, P], deviation [n, P])``: the spline control points of θ
            over the horizon, and the deviations the L1 regulariser n_reg penalises
            (``Δ - 1`` for HyperPM, zeros for models without a regulariser).
        """
        points, deviation = self.varying_points(history_states, history_controls,
                                                planned_controls, key=key, training=training)
        return full_points(self.theta_const, points, self.varying), deviation

    @property
    @abc.abstractmethod
    def theta_const(self) -> jax.Array:
        """θ_const ``[P]``: the value the trajectory returns to past the horizon."""
