"""Constant parameters θ (``const_s``, ``const_l``, and ``res`` over a residual model)."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.models import DynamicsModel
from hypermpc.predictors._base import Frozen, Predictor, from_raw, to_raw

__all__ = ["ConstantPredictor"]


class ConstantPredictor(Predictor):
    """One parameter vector held over the whole horizon (the paper's ``const_s`` / ``const_l``).

    Positive parameters are stored as logs; parameters flagged not learnable stay at their
    initial value (their gradient is stopped).
    """

    model: DynamicsModel = eqx.field(static=True)
    raw: jax.Array
    theta_const_field: ClassVar[str | None] = "raw"
    initial_raw: Frozen
    positive: Frozen
    learnable: Frozen
    n_control_points: int = eqx.field(static=True, default=1)
    varying: tuple[int, ...] = eqx.field(static=True, default=())

    def __init__(self, model: DynamicsModel, theta_init: np.ndarray | None = None):
        self.model = model
        theta = model.nominal if theta_init is None else model.check_theta(theta_init,
                                                                           "theta_init")
        raw = to_raw(theta, model.positive_mask).astype(np.float32)
        self.raw = jnp.asarray(raw)
        self.initial_raw = Frozen(raw)
        self.positive = Frozen(model.positive_mask)
        self.learnable = Frozen(model.learnable_mask)
        self.n_control_points = 1

    @property
    def theta_const(self) -> jax.Array:
        raw = jnp.where(self.learnable.value, self.raw, self.initial_raw.value)
        return from_raw(raw, self.positive.value)

    def varying_points(self, history_states, history_controls, planned_controls, *, key=None,
                       training=False):
        return (jnp.zeros((1, 0), self.raw.dtype),
                jnp.zeros((1, self.model.n_params), self.raw.dtype))

    def __call__(self, history_states, history_controls, planned_controls, *, key=None,
                 training=False):
        theta = self.theta_const[None, :]
        return theta, jnp.zeros_like(theta)
