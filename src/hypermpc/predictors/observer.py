"""A disturbance observer: the varying parameters estimated from the history, no training.

What an engineer tries first against an effect the model cannot see (cf. disturbance
observers, L1-adaptive control, INDI): measure the state derivative from the last samples
of the history by finite differences, compare it with the model's derivative under θ_const,
and attribute the difference to the parameters that may vary, by least squares,

    δ = argmin Σ_j ‖ẋ_j − f(x̄_j, u_j, θ_const + E δ)‖²,  ẋ_j = (x_{j+1} − x_j) / dt,
    x̄_j = (x_j + x_{j+1}) / 2,

linearised at θ_const (one Gauss–Newton step: exact for parameters that enter linearly,
such as the drone's additive frame forces). The estimate is held over the horizon: it
knows the present as well as the history allows and anticipates nothing, which is the
reference a predictor of parameter *trajectories* has to beat.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.models import DynamicsModel
from hypermpc.predictors._base import Frozen, Predictor

__all__ = ["ObserverPredictor"]


class ObserverPredictor(Predictor):
    """θ_const with its varying parameters estimated from the last ``samples`` intervals of
    the history (see the module docstring); nothing is trained.

    Args:
        model: the analytic model; its ``varying`` parameters are estimated.
        theta_const: ``[P]`` the constant parameters (the trained ``const_l``).
        sample_time: the history's sample time, s.
        samples: history intervals the least-squares fit pools (≥ 1).
        ridge: Tikhonov weight that keeps the fit defined where a parameter has no effect on
            the pooled samples (relative to the mean diagonal of JᵀJ).
    """

    model: DynamicsModel = eqx.field(static=True)
    theta: Frozen
    angles: Frozen
    sample_time: float = eqx.field(static=True)
    samples: int = eqx.field(static=True)
    ridge: float = eqx.field(static=True)
    n_control_points: int = eqx.field(static=True, default=1)
    varying: tuple[int, ...] = eqx.field(static=True, default=())

    def __init__(self, model: DynamicsModel, theta_const: np.ndarray, *, sample_time: float,
                 samples: int = 5, ridge: float = 1e-6):
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        if not sample_time > 0:
            raise ValueError(f"sample_time must be > 0, got {sample_time}")
        self.model = model
        self.theta = Frozen(np.asarray(model.check_theta(theta_const, "theta_const"),
                                       dtype=np.float32))
        self.angles = Frozen(np.array([v.angle for v in model.states]))
        self.sample_time = float(sample_time)
        self.samples = int(samples)
        self.ridge = float(ridge)
        self.varying = tuple(model.varying_indices)
        self.n_control_points = 1

    @property
    def theta_const(self) -> jax.Array:
        return self.theta.value

    def varying_points(self, history_states, history_controls, planned_controls, *, key=None,
                       training=False):
        if history_states.shape[0] < 2:
            raise ValueError("the observer needs a history of at least 2 samples")
        n = min(self.samples, history_states.shape[0] - 1)
        x = history_states[-n - 1:]
        u = history_controls[-n - 1:-1]  # u_j is held from x_j to x_{j+1}
        step = x[1:] - x[:-1]
        step = jnp.where(self.angles.value, jnp.arctan2(jnp.sin(step), jnp.cos(step)), step)
        measured = step / self.sample_time
        middle = x[:-1] + 0.5 * step
        theta, index = self.theta.value, np.asarray(self.varying)

        def derivative(values, xj, uj):
            return self.model.f_jax(xj, uj, theta.at[index].set(values))

        base = theta[index]
        predicted = jax.vmap(derivative, in_axes=(None, 0, 0))(base, middle, u)
        jac = jax.vmap(jax.jacfwd(derivative), in_axes=(None, 0, 0))(base, middle, u)
        residual = (measured - predicted).reshape(-1)  # [n nx]
        jac = jac.reshape(-1, len(self.varying))  # [n nx, V]
        normal = jac.T @ jac
        scale = jnp.maximum(jnp.trace(normal) / normal.shape[0], 1e-12)
        ridge = self.ridge * scale * jnp.eye(normal.shape[0], dtype=normal.dtype)
        delta = jnp.linalg.solve(normal + ridge, jac.T @ residual)
        points = (base + delta)[None, :]
        return points, jnp.zeros((1, self.model.n_params), points.dtype)
