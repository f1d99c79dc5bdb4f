"""The residual model variant ``ẋ = f(x, u, θ_nom) + NN(x, u)`` (baseline ``res``).

As in the authors' code the network's weights *are* the model's parameters, so the
residual model is an ordinary :class:`DynamicsModel` — the same definition runs in JAX and
CasADi — and it is trained by the constant-parameter predictor. The nominal physical
parameters are fixed (not learnable) at the values of a previously trained constant model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hypermpc.models._base import DynamicsModel, Parameter

__all__ = ["ResidualSpec", "residual_model"]


@dataclass(frozen=True)
class ResidualSpec:
    """Everything needed to rebuild a residual model (stored with checkpoints).

    Attributes:
        hidden: hidden layer widths (the paper's pendulum: ``(16,)``).
        outputs: indices of the state derivatives the network corrects (pendulum: ``(1,)``,
            the angular acceleration).
        state_scale: divisor per non-angle state in the network input (angles enter as
            sin/cos and ignore their entry).
        control_scale: divisor per control.
        init_scale: factor on the default (Kaiming-uniform) initialisation (reference: 0.1).
        seed: seed of the initial weights.
        inputs: indices of the states fed to the network (None: all; the drone's leaves out
            the position, which the dynamics do not depend on).
        use_controls: feed the controls to the network too.
    """

    hidden: tuple[int, ...] = (16,)
    outputs: tuple[int, ...] = (1,)
    state_scale: tuple[float, ...] = ()
    control_scale: tuple[float, ...] = ()
    init_scale: float = 0.1
    seed: int = 0
    inputs: tuple[int, ...] | None = None
    use_controls: bool = True

    def __post_init__(self) -> None:
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden widths must be >= 1, got {self.hidden}")


def _inputs(base: DynamicsModel, spec: ResidualSpec) -> list[int]:
    inputs = list(range(base.nx)) if spec.inputs is None else list(spec.inputs)
    if any(i < 0 or i >= base.nx for i in inputs):
        raise ValueError(f"ResidualSpec.inputs {spec.inputs} must index the {base.nx} states")
    return inputs


def _layer_sizes(base: DynamicsModel, spec: ResidualSpec) -> list[int]:
    n_in = sum(2 if base.states[i].angle else 1 for i in _inputs(base, spec))
    n_in += base.nu if spec.use_controls else 0
    return [n_in, *spec.hidden, len(spec.outputs)]


def _initial_weights(sizes: Sequence[int], spec: ResidualSpec) -> np.ndarray:
    rng = np.random.default_rng(spec.seed)
    flat = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        bound = 1.0 / np.sqrt(n_in)  # PyTorch's default Linear init range
        flat.append(rng.uniform(-bound, bound, n_out * n_in))
        flat.append(rng.uniform(-bound, bound, n_out))
    return spec.init_scale * np.concatenate(flat)


def residual_model(base: DynamicsModel, theta_nominal: np.ndarray, spec: ResidualSpec,
                   *, weights: np.ndarray | None = None, train: str = "network"
                   ) -> DynamicsModel:
    """Build ``f_res(x, u, θ) = f(x, u, θ_nom) + [0 …, NN(x, u), … 0]``.

    Args:
        base: the analytic model.
        theta_nominal: ``[P_base]`` physical parameters (e.g. trained ``const_l``).
        spec: network layout and input scaling.
        weights: the network's flattened weights (default: a fresh initialisation).
        train: ``"network"`` — the weights are learnable and the physical parameters fixed
            (the ``res`` baseline); ``"varying"`` — the weights are fixed (a trained ``res``
            network) and the base parameters that vary stay learnable and varying, so that
            HyperPM or HyperDynamics predict them on top of the residual model (the drone's
            ``hyperpm_res``, ``hd_l_res``).

    Returns:
        A model whose parameters are the base parameters followed by the flattened network
        weights ``[W_0 (row-major out×in), b_0, W_1, b_1, …]``.
    """
    if train not in ("network", "varying"):
        raise ValueError(f"train must be 'network' or 'varying', got {train!r}")
    theta_nominal = base.check_theta(theta_nominal, "theta_nominal")
    if len(spec.state_scale) != base.nx or len(spec.control_scale) != base.nu:
        raise ValueError(
            f"ResidualSpec needs {base.nx} state scales and {base.nu} control scales, got "
            f"{len(spec.state_scale)} and {len(spec.control_scale)}"
        )
    if any(i < 0 or i >= base.nx for i in spec.outputs):
        raise ValueError(f"ResidualSpec.outputs {spec.outputs} must index the {base.nx} states")
    sizes = _layer_sizes(base, spec)
    fresh = _initial_weights(sizes, spec)
    if weights is None:
        weights = fresh
    elif np.shape(weights) != fresh.shape:
        raise ValueError(f"weights: the network {sizes} has {fresh.size} weights, got "
                         f"{np.size(weights)}")
    n_base = base.n_params
    inputs = _inputs(base, spec)

    def dynamics(ops, x, u, theta):
        feats = []
        for i in inputs:
            if base.states[i].angle:
                feats += [ops.sin(x[i]), ops.cos(x[i])]
            else:
                feats.append(x[i] / spec.state_scale[i])
        if spec.use_controls:
            feats += [u[j] / spec.control_scale[j] for j in range(base.nu)]
        h = ops.stack(feats)
        offset = n_base
        for layer, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            w = ops.matrix(theta[offset:offset + n_out * n_in], n_out, n_in)
            offset += n_out * n_in
            b = theta[offset:offset + n_out]
            offset += n_out
            h = ops.matvec(w, h) + b
            if layer < len(sizes) - 2:
                h = ops.tanh(h)
        xdot = base.dynamics(ops, x, u, theta[:n_base])
        rows = []
        for i in range(base.nx):
            rows.append(xdot[i] + h[spec.outputs.index(i)] if i in spec.outputs else xdot[i])
        return ops.stack(rows)

    keep = train == "varying"
    params = tuple(
        Parameter(p.name, p.unit, float(v), learnable=keep and p.varies, positive=p.positive,
                  description=p.description if keep and p.varies
                  else f"{p.description} (fixed in the residual model)",
                  varies=keep and p.varies, additive=p.additive)
        for p, v in zip(base.parameters, theta_nominal, strict=True)
    ) + tuple(Parameter(f"nn{k}", "-", float(w), learnable=not keep, varies=False)
              for k, w in enumerate(np.asarray(weights, dtype=float)))
    return DynamicsModel(
        name=f"{base.name}_residual",
        states=base.states,
        controls=base.controls,
        parameters=params,
        dynamics=dynamics,
        description=f"{base.name} plus a residual network {sizes} (tanh).",
    )
