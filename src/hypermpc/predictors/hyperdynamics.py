"""HyperDynamics (``hd_s``, ``hd_l``): one parameter vector from the history, held constant.

The paper's HD baseline (Sec. 4.1) as the authors' code builds it: GRU encoder ->
Linear(d_h, width) -> ReLU -> Linear(width, P), additive on a fixed base
``θ = θ_base + fc(h)`` (unbounded, not log-parametrised), last layers initialised
``N(0, 0.001²)`` with zero biases so it starts at θ_base.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.errors import ConfigError
from hypermpc.models import DynamicsModel
from hypermpc.predictors._base import (
    Frozen,
    GRUEncoder,
    HistoryNormaliser,
    Predictor,
    full_points,
    small_normal,
)

__all__ = ["HyperDynamicsPredictor"]


class HyperDynamicsPredictor(Predictor):
    """θ = θ_base + MLP(GRU(history)), one vector for the whole horizon."""

    model: DynamicsModel = eqx.field(static=True)
    normaliser: HistoryNormaliser
    encoder: GRUEncoder
    layers: tuple[eqx.nn.Linear, ...]
    theta_base: Frozen
    learnable: Frozen
    varying: tuple[int, ...] = eqx.field(static=True, default=())
    n_control_points: int = eqx.field(static=True, default=1)

    def __init__(self, model: DynamicsModel, normaliser: HistoryNormaliser,
                 theta_base: np.ndarray, *, gru_size: int, mlp_width: int, mlp_layers: int = 2,
                 key: jax.Array):
        if mlp_layers < 1:
            raise ConfigError(f"mlp_layers must be >= 1, got {mlp_layers}")
        self.model = model
        self.normaliser = normaliser
        keys = jax.random.split(key, mlp_layers + 1)
        self.encoder = GRUEncoder(normaliser.n_features, gru_size, key=keys[0])
        self.varying = model.varying_indices
        sizes = [gru_size] + [mlp_width] * (mlp_layers - 1) + [len(self.varying)]
        layers = []
        for k, (n_in, n_out) in zip(keys[1:], zip(sizes[:-1], sizes[1:], strict=True),
                                    strict=True):
            lin = eqx.nn.Linear(n_in, n_out, key=k)
            lin = eqx.tree_at(lambda m: (m.weight, m.bias), lin,
                              (small_normal(k, (n_out, n_in)), jnp.zeros(n_out)))
            layers.append(lin)
        self.layers = tuple(layers)
        self.theta_base = Frozen(np.asarray(model.check_theta(theta_base, "theta_base"),
                                            dtype=np.float32))
        self.learnable = Frozen(model.learnable_mask)
        self.n_control_points = 1

    @property
    def theta_const(self) -> jax.Array:
        return self.theta_base.value

    def varying_points(self, history_states, history_controls, planned_controls, *, key=None,
                       training=False):
        h = self.encoder(self.normaliser(history_states, history_controls))
        for lin in self.layers[:-1]:
            h = jax.nn.relu(lin(h))
        out = self.layers[-1](h)
        index = np.asarray(self.varying)
        if len(self.varying) == self.model.n_params:
            out = jnp.where(self.learnable.value, out, 0.0)
        points = (self.theta_base.value[index] + out)[None, :]
        return points, jnp.zeros((1, self.model.n_params), points.dtype)

    def __call__(self, history_states, history_controls, planned_controls, *, key=None,
                 training=False):
        points, deviation = self.varying_points(history_states, history_controls,
                                                planned_controls, key=key, training=training)
        return full_points(self.theta_base.value, points, self.varying), deviation
