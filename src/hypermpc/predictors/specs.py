"""Predictor specifications (names of SPEC §4) and the factory that builds them.

A :class:`PredictorSpec` is a frozen description — architecture, training mode, batch size,
regulariser — from which :func:`build_predictor` makes the module. Specs are stored in
checkpoints so a run can be rebuilt.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.models import DynamicsModel
from hypermpc.models.residual import ResidualSpec, residual_model
from hypermpc.predictors._base import HistoryNormaliser, Predictor
from hypermpc.predictors.constant import ConstantPredictor
from hypermpc.predictors.hyperdynamics import HyperDynamicsPredictor
from hypermpc.predictors.hyperpm import HyperPMPredictor

__all__ = [
    "PREDICTOR_NAMES",
    "HyperDynamicsConfig",
    "HyperPMConfig",
    "ResidualConfig",
    "PredictorSpec",
    "build_predictor",
    "cast_floats",
    "float_dtype",
]

PREDICTOR_NAMES = ("const_s", "const_l", "hd_s", "hd_l", "res", "hyperpm", "hyperpm_eac")
"""The trainable predictors, in the paper's table order (``oracle`` is MPC-only)."""


@dataclass(frozen=True)
class HyperDynamicsConfig:
    """HyperDynamics network: GRU hidden size and MLP (``mlp_layers`` linear layers)."""

    gru_size: int
    mlp_width: int
    mlp_layers: int = 2


@dataclass(frozen=True)
class HyperPMConfig:
    """HyperPM hyper-parameters (paper appendix tables; reference §1.6 for the rest)."""

    n_control_points: int
    gru_size: int
    features: int
    hidden2: int = 64
    delta_max: float = 1.0
    sigma_robust: float = 0.2
    band: int = 3
    last_point_on_const: bool = True
    use_planned_controls: bool = True

    def __post_init__(self) -> None:
        if self.n_control_points < 1:
            raise ValueError(f"n_control_points must be >= 1, got {self.n_control_points}")


@dataclass(frozen=True)
class ResidualConfig:
    """Residual network hidden widths (activation tanh)."""

    hidden: tuple[int, ...] = (16,)
    outputs: tuple[int, ...] = (1,)


Architecture = HyperDynamicsConfig | HyperPMConfig | ResidualConfig | None


@dataclass(frozen=True)
class PredictorSpec:
    """One predictor of SPEC §4 with its training settings.

    Attributes:
        name: the interface name (``const_s``, ``hyperpm``, ...).
        mode: ``"single"`` (one-step loss) or ``"long"`` (BPTT over the horizon).
        batch_size: mini-batch size.
        n_reg: weight of the L1 penalty on the deviations (HyperPM's n_reg).
        architecture: network settings (None for the constant predictors).
        init_from: name of the predictor whose trained θ initialises this one (θ_const,
            θ_base or the residual's fixed nominal parameters), or None for the model's
            nominal values.
    """

    name: str
    mode: Literal["single", "long"]
    batch_size: int
    n_reg: float = 0.0
    architecture: Architecture = None
    init_from: str | None = "const_l"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in ("single", "long"):
            raise ValueError(f"mode must be 'single' or 'long', got {self.mode!r}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.n_reg < 0:
            raise ValueError(f"n_reg must be >= 0, got {self.n_reg}")

    @property
    def kind(self) -> str:
        return {HyperDynamicsConfig: "hyperdynamics", HyperPMConfig: "hyperpm",
                ResidualConfig: "residual", type(None): "constant"}[type(self.architecture)]

    def to_dict(self) -> dict:
        out = asdict(self)
        out["kind"] = self.kind
        return out

    @classmethod
    def from_dict(cls, data: dict) -> PredictorSpec:
        data = dict(data)
        kind = data.pop("kind")
        arch = data.pop("architecture")
        arch_cls = {"hyperdynamics": HyperDynamicsConfig, "hyperpm": HyperPMConfig,
                    "residual": ResidualConfig, "constant": None}[kind]
        if arch_cls is not None:
            arch = arch_cls(**{k: tuple(v) if isinstance(v, list) else v
                               for k, v in arch.items()})
        return cls(architecture=arch, **data)


def build_predictor(spec: PredictorSpec, model: DynamicsModel, normaliser: HistoryNormaliser,
                    *, horizon: int, theta_init: np.ndarray | None = None,
                    key: jax.Array, dtype=jnp.float32) -> Predictor:
    """Build the module for ``spec``.

    Args:
        spec: what to build.
        model: the analytic model (the residual variant wraps it).
        normaliser: history normaliser fitted on the training split.
        horizon: planned-control samples ``H`` (HyperPM's fit operator).
        theta_init: ``[P]`` initial physical parameters (the trained ``const_l`` for the
            models that start from it); the model's nominal values if None.
        key: PRNG key for the initial weights.
        dtype: floating dtype of every array of the module (float32 for training speed;
            float64 for tight numerical checks). Training casts its data to it.
    """
    return cast_floats(_build(spec, model, normaliser, horizon, theta_init, key), dtype)


def cast_floats(module, dtype):
    """Cast every floating-point array of a module to ``dtype`` (others unchanged)."""
    return jax.tree_util.tree_map(
        lambda leaf: leaf.astype(dtype) if eqx.is_inexact_array(leaf) else leaf, module)


def float_dtype(module):
    """The floating dtype of a module's arrays (float32 if it has none)."""
    for leaf in jax.tree_util.tree_leaves(module):
        if eqx.is_inexact_array(leaf):
            return leaf.dtype
    return jnp.float32


def _build(spec, model, normaliser, horizon, theta_init, key) -> Predictor:
    theta = model.nominal if theta_init is None else model.check_theta(theta_init,
                                                                       "theta_init")
    arch = spec.architecture
    if arch is None:
        return ConstantPredictor(model, theta)
    if isinstance(arch, HyperDynamicsConfig):
        return HyperDynamicsPredictor(model, normaliser, theta, gru_size=arch.gru_size,
                                      mlp_width=arch.mlp_width, mlp_layers=arch.mlp_layers,
                                      key=key)
    if isinstance(arch, HyperPMConfig):
        return HyperPMPredictor(
            model, normaliser, theta, horizon=horizon, n_control_points=arch.n_control_points,
            gru_size=arch.gru_size, features=arch.features, hidden2=arch.hidden2,
            delta_max=arch.delta_max, sigma_robust=arch.sigma_robust, band=arch.band,
            last_point_on_const=arch.last_point_on_const,
            use_planned_controls=arch.use_planned_controls, key=key)
    if isinstance(arch, ResidualConfig):
        scales = np.asarray(normaliser.state_scale.value, dtype=float)
        res_spec = ResidualSpec(
            hidden=arch.hidden, outputs=arch.outputs, state_scale=tuple(scales.tolist()),
            control_scale=tuple(np.asarray(normaliser.control_scale.value,
                                           dtype=float).tolist()),
            seed=int(jax.random.randint(key, (), 0, 2**31 - 1)))
        return ConstantPredictor(residual_model(model, theta, res_spec))
    raise TypeError(f"unknown architecture {type(arch).__name__}")
