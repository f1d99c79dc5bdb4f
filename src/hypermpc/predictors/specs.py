"""Predictor specifications (``const_s`` … ``hyperpm_eac`` and variants) and their factory.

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

from hypermpc.errors import ConfigError
from hypermpc.models import DynamicsModel
from hypermpc.models.residual import ResidualSpec, residual_model
from hypermpc.predictors._base import HistoryNormaliser, Predictor
from hypermpc.predictors.constant import ConstantPredictor
from hypermpc.predictors.hyperdynamics import HyperDynamicsPredictor
from hypermpc.predictors.hyperpm import HyperPMPredictor
from hypermpc.predictors.observer import ObserverPredictor

__all__ = [
    "PREDICTOR_NAMES",
    "PAPER_REFERENCE",
    "HyperDynamicsConfig",
    "HyperPMConfig",
    "ResidualConfig",
    "ObserverConfig",
    "PredictorSpec",
    "build_predictor",
    "cast_floats",
    "float_dtype",
]

PREDICTOR_NAMES = ("const_s", "const_l", "hd_s", "hd_l", "res", "hyperpm", "hyperpm_eac")
"""The trainable predictors, in the paper's table order (``oracle`` is MPC-only)."""
PAPER_REFERENCE = "const_s"
"""The predictor the paper's prediction tables relate the others to (a system's default)."""


@dataclass(frozen=True)
class HyperDynamicsConfig:
    """HyperDynamics network: GRU hidden size and MLP (``mlp_layers`` linear layers)."""

    gru_size: int
    mlp_width: int
    mlp_layers: int = 2


@dataclass(frozen=True)
class ObserverConfig:
    """The disturbance observer (:class:`~hypermpc.predictors.observer.ObserverPredictor`):
    history intervals pooled by its least-squares fit. It has nothing to train."""

    samples: int = 5

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise ConfigError(f"samples must be >= 1, got {self.samples}")


@dataclass(frozen=True)
class HyperPMConfig:
    """HyperPM hyper-parameters (the paper's appendix tables; the authors' code for the rest)."""

    n_control_points: int
    gru_size: int
    features: int
    hidden2: int = 64
    delta_max: float = 1.0
    sigma_robust: float = 0.2
    band: int = 3
    last_point_on_const: bool = True
    use_planned_controls: bool = True
    observer: ObserverConfig | None = None
    """Centre the additive parameters on a disturbance observer's estimate of the present
    (``hyperpm_dob``); None: on θ_const (the paper's HyperPM)."""

    def __post_init__(self) -> None:
        if isinstance(self.observer, dict):  # read back from config.json
            object.__setattr__(self, "observer", ObserverConfig(**self.observer))
        if self.n_control_points < 1:
            raise ConfigError(f"n_control_points must be >= 1, got {self.n_control_points}")


@dataclass(frozen=True)
class ResidualConfig:
    """Residual network: hidden widths (tanh), the state derivatives it corrects, the states
    it reads (None: all) and whether it reads the controls."""

    hidden: tuple[int, ...] = (16,)
    outputs: tuple[int, ...] = (1,)
    inputs: tuple[int, ...] | None = None
    use_controls: bool = True


Architecture = HyperDynamicsConfig | HyperPMConfig | ResidualConfig | ObserverConfig | None


@dataclass(frozen=True)
class PredictorSpec:
    """One predictor (a paper baseline, HyperPM or a variant) with its training settings.

    Attributes:
        name: the interface name (``const_s``, ``hyperpm``, ...).
        mode: ``"single"`` (one-step loss) or ``"long"`` (BPTT over the horizon).
        batch_size: mini-batch size.
        n_reg: weight of the L1 penalty on the deviations (HyperPM's n_reg).
        architecture: network settings (None for the constant predictors).
        init_from: name of the predictor whose trained θ initialises this one (θ_const,
            θ_base or the residual's fixed nominal parameters), or None for the model's
            nominal values.
        residual: for a HyperPM or HyperDynamics predictor, predict the varying parameters
            of the residual model (this network layout) whose trained weights come from
            ``init_from`` (a ``res`` run), the network frozen — the drone's
            ``hyperpm_res``/``hd_l_res``. None: the analytic model itself.
        history_rates: the networks also read the sample-to-sample increments of the
            history's non-angle states, each scaled by its own size
            (:class:`~hypermpc.predictors.HistoryNormaliser`).
    """

    name: str
    mode: Literal["single", "long"]
    batch_size: int
    n_reg: float = 0.0
    architecture: Architecture = None
    init_from: str | None = "const_l"
    extra: dict[str, Any] = field(default_factory=dict)
    residual: ResidualConfig | None = None
    history_rates: bool = False

    def __post_init__(self) -> None:
        if self.mode not in ("single", "long"):
            raise ConfigError(f"mode must be 'single' or 'long', got {self.mode!r}")
        if self.batch_size < 1:
            raise ConfigError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.n_reg < 0:
            raise ConfigError(f"n_reg must be >= 0, got {self.n_reg}")
        if self.residual is not None and (self.init_from is None or isinstance(
                self.architecture, ResidualConfig | type(None))):
            raise ConfigError(f"{self.name}: residual= needs a HyperPM or HyperDynamics "
                              "architecture and init_from naming the trained res run")

    @property
    def kind(self) -> str:
        return {HyperDynamicsConfig: "hyperdynamics", HyperPMConfig: "hyperpm",
                ResidualConfig: "residual", ObserverConfig: "observer",
                type(None): "constant"}[type(self.architecture)]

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
                    "residual": ResidualConfig, "observer": ObserverConfig,
                    "constant": None}[kind]
        if arch_cls is not None:
            arch = _config(arch_cls, arch)
        residual = data.pop("residual", None)
        residual = None if residual is None else _config(ResidualConfig, residual)
        return cls(architecture=arch, residual=residual, **data)


def _config(cls, values: dict):
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def build_predictor(spec: PredictorSpec, model: DynamicsModel, normaliser: HistoryNormaliser,
                    *, horizon: int, theta_init: np.ndarray | None = None,
                    key: jax.Array, dtype=jnp.float32,
                    sample_time: float | None = None) -> Predictor:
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
        sample_time: the data's sample time, s (the observer differentiates its history).
    """
    return cast_floats(_build(spec, model, normaliser, horizon, theta_init, key, sample_time),
                       dtype)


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


def _residual_spec(config: ResidualConfig, normaliser: HistoryNormaliser, key) -> ResidualSpec:
    return ResidualSpec(
        hidden=config.hidden, outputs=config.outputs, inputs=config.inputs,
        use_controls=config.use_controls,
        state_scale=tuple(np.asarray(normaliser.state_scale.value, dtype=float).tolist()),
        control_scale=tuple(np.asarray(normaliser.control_scale.value, dtype=float).tolist()),
        seed=int(jax.random.randint(key, (), 0, 2**31 - 1)))


def _observer(config: ObserverConfig, model, theta, sample_time, name: str
              ) -> ObserverPredictor:
    if sample_time is None:
        raise ValueError(f"{name}: the observer needs the data's sample_time")
    return ObserverPredictor(model, theta, sample_time=sample_time, samples=config.samples)


def _build(spec, model, normaliser, horizon, theta_init, key, sample_time) -> Predictor:
    if spec.residual is not None:
        if theta_init is None:
            raise ConfigError(f"{spec.name}: predicting on the residual model needs the trained "
                              f"{spec.init_from!r} run's parameters (theta_init / --init)")
        full = np.asarray(theta_init, dtype=float)
        n = model.n_params
        model = residual_model(model, full[:n], _residual_spec(spec.residual, normaliser, key),
                               weights=full[n:], train="varying")
        theta_init = full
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
            use_planned_controls=arch.use_planned_controls, key=key,
            observer=None if arch.observer is None else _observer(arch.observer, model, theta,
                                                                  sample_time, spec.name))
    if isinstance(arch, ObserverConfig):
        return _observer(arch, model, theta, sample_time, spec.name)
    if isinstance(arch, ResidualConfig):
        return ConstantPredictor(residual_model(model, theta, _residual_spec(arch, normaliser,
                                                                             key)))
    raise TypeError(f"unknown architecture {type(arch).__name__}")
