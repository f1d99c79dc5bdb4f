"""HyperPM (``hyperpm``) and its ablation without planned-control input (``hyperpm_eac``).

The network of the paper's appendix A.1, as the authors' ``CausalHyperModel2`` builds it::

    h   = GRU(normalise(history))                       [d_h]
    a1  = tanh(W_up h + b_up)                           [32]
    l   = flatten(fit(planned controls) ⊙ noise)        [n·nu]  control-point-major
    m1  = tanh(M1 ⊙ W1 · l + W_h1 a1 + b_h1)            [n·f]   M1 block-causal
    a2  = tanh(W_12 a1 + b_12)                          [hl2]
    o   = M2 ⊙ W2 · m1 + W_h2 a2 + b_h2                 [n·V]   M2 block-causal
    Δ   = 1 + Δ_max · tanh(o)                           [n, V]
    θ_i = θ_const · Δ_i                                 (θ_const = exp(c) if positive)

for the V parameters the model lets vary (every learnable one by default); the others stay
at θ_const. A parameter flagged ``additive`` (a zero-centred force: the paper's drone
frame forces) varies as ``θ_i = θ_const + Δ_max · tanh(o)`` in its own unit instead.

The noise multiplies every control point except the first by ``N(1, σ_robust)`` and is
applied in training only. ``W1, W2, W_12, W_h2 ~ N(0, 0.001²)`` with zero biases, so at
initialisation ``θ ≈ θ_const``. With ``last_point_on_const`` the last control point is
exactly θ_const, so the trajectory ends on it and extends past the horizon continuously.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.bspline import fit_matrix
from hypermpc.errors import ConfigError
from hypermpc.models import DynamicsModel
from hypermpc.predictors._base import (
    Frozen,
    GRUEncoder,
    HistoryNormaliser,
    Predictor,
    from_raw,
    small_normal,
    to_raw,
)
from hypermpc.predictors.observer import ObserverPredictor

__all__ = ["causal_block_mask", "CausalMaskedLinear", "HyperPMPredictor"]

UPSCALE_WIDTH = 32
"""Width of the history upscaling layer (hard-coded to 32 in the reference code)."""


def causal_block_mask(n_blocks: int, block_in: int, block_out: int, band: int = -1
                      ) -> np.ndarray:
    """Block-lower-triangular mask ``[n·block_out, n·block_in]``.

    Output block ``i`` may read input blocks ``j`` with ``max(0, i - band + 1) <= j <= i``
    (``band = -1``: all ``j <= i``).
    """
    i = np.arange(n_blocks)[:, None]
    j = np.arange(n_blocks)[None, :]
    allowed = j <= i
    if band > 0:
        allowed &= j > i - band
    return np.kron(allowed, np.ones((block_out, block_in), dtype=bool))


class CausalMaskedLinear(eqx.Module):
    """A dense linear map (no bias) whose weight is multiplied by a fixed causal mask."""

    weight: jax.Array
    mask: Frozen

    def __init__(self, n_blocks, block_in, block_out, band, *, key, std=1e-3):
        self.mask = Frozen(causal_block_mask(n_blocks, block_in, block_out, band))
        self.weight = small_normal(key, self.mask.value.shape, std)

    def __call__(self, x):
        return (self.weight * self.mask.value) @ x


def _linear(n_in, n_out, key, small: bool):
    lin = eqx.nn.Linear(n_in, n_out, key=key)
    if small:
        lin = eqx.tree_at(lambda m: (m.weight, m.bias), lin,
                          (small_normal(key, (n_out, n_in)), jnp.zeros(n_out)))
    return lin


class HyperPMPredictor(Predictor):
    """The Hyper Prediction Model: a parameter trajectory from history and planned controls.

    Args (constructor):
        model: dynamics model whose parameters are predicted.
        normaliser: history feature normaliser (fitted on the training split).
        theta_const: initial θ_const ``[P]`` (e.g. the trained ``const_l`` values).
        horizon: number of planned-control samples ``H`` the fit operator expects.
        n_control_points: ``n`` B-spline control points (for controls and parameters).
        gru_size: GRU hidden size ``d_h``.
        features: causal features per control point ``f``.
        hidden2: width ``hl2`` of the history branch of the second layer.
        delta_max: Δ_max, the bound of the relative deviation.
        sigma_robust: σ_robust of the multiplicative control-point noise (training only).
        band: band limit ``tbs`` of the causal masks (-1: none).
        last_point_on_const: force the last control point to θ_const.
        use_planned_controls: False gives the ``hyperpm_eac`` ablation.
        key: PRNG key.
        observer: centre the additive parameters' deviations on this observer's estimate
            of the present (:class:`~hypermpc.predictors.observer.ObserverPredictor`)
            instead of θ_const: the network then predicts how the parameters move away
            from what the history says they are now (the last control point, if forced,
            stays on that estimate).
    """

    model: DynamicsModel = eqx.field(static=True)
    n_control_points: int = eqx.field(static=True)
    delta_max: float = eqx.field(static=True)
    sigma_robust: float = eqx.field(static=True)
    last_point_on_const: bool = eqx.field(static=True)
    use_planned_controls: bool = eqx.field(static=True)
    varying: tuple[int, ...] = eqx.field(static=True)
    normaliser: HistoryNormaliser
    encoder: GRUEncoder
    upscale: eqx.nn.Linear
    causal1: CausalMaskedLinear
    hist1: eqx.nn.Linear
    hist2a: eqx.nn.Linear
    causal2: CausalMaskedLinear
    hist2b: eqx.nn.Linear
    fit: Frozen
    raw_const: jax.Array
    theta_const_field: ClassVar[str | None] = "raw_const"
    initial_raw: Frozen
    positive: Frozen
    learnable: Frozen
    additive: Frozen
    observer: ObserverPredictor | None

    def __init__(self, model: DynamicsModel, normaliser: HistoryNormaliser,
                 theta_const: np.ndarray, *, horizon: int, n_control_points: int,
                 gru_size: int, features: int, hidden2: int, delta_max: float,
                 sigma_robust: float, band: int = -1, last_point_on_const: bool = True,
                 use_planned_controls: bool = True, key: jax.Array,
                 observer: ObserverPredictor | None = None):
        if not 0 < delta_max:
            raise ConfigError(f"delta_max must be > 0, got {delta_max}")
        if sigma_robust < 0:
            raise ConfigError(f"sigma_robust must be >= 0, got {sigma_robust}")
        n, nu = n_control_points, model.nu
        self.varying = model.varying_indices
        P = len(self.varying)
        if P == 0:
            raise ConfigError(f"model {model.name!r} has no parameter that may vary; HyperPM "
                              "needs at least one (Parameter(varies=True))")
        self.model = model
        self.n_control_points = n
        self.delta_max = float(delta_max)
        self.sigma_robust = float(sigma_robust)
        self.last_point_on_const = bool(last_point_on_const)
        self.use_planned_controls = bool(use_planned_controls)
        self.normaliser = normaliser
        k = jax.random.split(key, 7)
        self.encoder = GRUEncoder(normaliser.n_features, gru_size, key=k[0])
        self.upscale = _linear(gru_size, UPSCALE_WIDTH, k[1], small=False)
        self.causal1 = CausalMaskedLinear(n, nu, features, band, key=k[2])
        self.hist1 = _linear(UPSCALE_WIDTH, n * features, k[3], small=False)
        self.hist2a = _linear(UPSCALE_WIDTH, hidden2, k[4], small=True)
        self.causal2 = CausalMaskedLinear(n, features, P, band, key=k[5])
        self.hist2b = _linear(hidden2, n * P, k[6], small=True)
        self.fit = Frozen(fit_matrix(n, horizon).astype(np.float32))
        theta = model.check_theta(theta_const, "theta_const")
        raw = to_raw(theta, model.positive_mask).astype(np.float32)
        self.raw_const = jnp.asarray(raw)
        self.initial_raw = Frozen(raw)
        self.positive = Frozen(model.positive_mask)
        self.learnable = Frozen(model.learnable_mask)
        self.additive = Frozen(model.additive_mask[list(self.varying)])
        if observer is not None and not self.additive.value.any():
            raise ConfigError(f"model {model.name!r} has no additive varying parameter for the "
                              "observer to centre on")
        self.observer = observer

    @property
    def horizon(self) -> int:
        """Number of planned-control samples the fit operator expects."""
        return self.fit.value.shape[1]

    @property
    def theta_const(self) -> jax.Array:
        raw = jnp.where(self.learnable.value, self.raw_const, self.initial_raw.value)
        return from_raw(raw, self.positive.value)

    def planned_control_points(self, planned_controls, *, key=None, training=False):
        """Least-squares control points of the scaled planned controls ``[n, nu]``."""
        points = self.fit.value @ self.normaliser.scale_controls(planned_controls)
        if training and self.sigma_robust > 0:
            if key is None:
                raise ValueError("HyperPM needs a PRNG key in training mode (σ_robust noise)")
            noise = 1.0 + self.sigma_robust * jax.random.normal(key, points.shape, points.dtype)
            noise = noise.at[0].set(1.0)  # the first point is not perturbed (authors' code)
            points = points * noise
        return points

    def deltas(self, history_states, history_controls, planned_controls, *, key=None,
               training=False):
        """Relative factors Δ ``[n, V]`` of the varying parameters (``θ_i = θ_const ⊙ Δ_i``);
        for additive parameters ``Δ − 1`` is the amount added."""
        n, P = self.n_control_points, len(self.varying)
        h = self.encoder(self.normaliser(history_states, history_controls))
        a1 = jnp.tanh(self.upscale(h))
        pre1 = self.hist1(a1)
        if self.use_planned_controls:
            points = self.planned_control_points(planned_controls, key=key, training=training)
            pre1 = pre1 + self.causal1(points.reshape(-1))
        m1 = jnp.tanh(pre1)
        a2 = jnp.tanh(self.hist2a(a1))
        out = (self.causal2(m1) + self.hist2b(a2)).reshape(n, P)
        delta = 1.0 + self.delta_max * jnp.tanh(out)
        if self.last_point_on_const:
            delta = delta.at[-1].set(1.0)
        return delta

    def varying_points(self, history_states, history_controls, planned_controls, *, key=None,
                       training=False):
        delta = self.deltas(history_states, history_controls, planned_controls, key=key,
                            training=training)
        base = self.theta_const[np.asarray(self.varying)][None, :]
        if self.observer is not None:
            present, _ = self.observer.varying_points(history_states, history_controls,
                                                      planned_controls)
            base = jnp.where(self.additive.value, present, base)
        deviation = delta - 1.0
        if not self.model.additive_mask.any():  # every varying parameter relative
            return base * delta, deviation
        return jnp.where(self.additive.value, base + deviation, base * delta), deviation
