"""The dynamics-model description shared by training (JAX) and MPC (CasADi)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import jax.numpy as jnp
import numpy as np

from hypermpc.ops import CASADI_OPS, JAX_OPS

__all__ = ["Variable", "Parameter", "DynamicsModel"]


@dataclass(frozen=True)
class Variable:
    """A named state or control channel.

    Attributes:
        name: identifier used in schemas and reports.
        unit: SI unit, e.g. ``"rad"``.
        angle: True for angles (fed to networks as sin/cos, errors may be wrapped).
        description: free text for ``--help`` and reports.
        feature: False keeps the channel out of the networks' history input (the drone's
            position, which its dynamics do not depend on and which drifts without bound).
    """

    name: str
    unit: str
    angle: bool = False
    description: str = ""
    feature: bool = True


@dataclass(frozen=True)
class Parameter:
    """A named model parameter θ_i.

    Attributes:
        name: identifier.
        unit: SI unit.
        nominal: initial guess θ_init (not the true value).
        learnable: whether training may change its constant value θ_const.
        positive: whether it must stay > 0 (log-parametrised in constant models).
        description: free text.
        varies: whether HyperPM and HyperDynamics may vary it over time (default: when it
            is learnable). The drone's drag and inertias are fitted as constants only, its
            frame forces vary.
        additive: its variation is additive, ``θ = θ_const + Δ_max·tanh(·)`` in the unit of
            the parameter (zero-centred quantities such as a force), instead of HyperPM's
            relative ``θ_const·(1 + Δ_max·tanh(·))``.
    """

    name: str
    unit: str
    nominal: float
    learnable: bool = True
    positive: bool = False
    description: str = ""
    varies: bool | None = None
    additive: bool = False

    def __post_init__(self) -> None:
        if self.positive and not self.nominal > 0:
            raise ValueError(
                f"parameter {self.name!r} is flagged positive but its nominal value is "
                f"{self.nominal}; give a positive nominal value or drop positive=True"
            )
        if self.varies is None:
            object.__setattr__(self, "varies", self.learnable)
        if self.additive and self.positive:
            raise ValueError(f"parameter {self.name!r}: an additive (zero-centred) parameter "
                             "cannot be positive")


DynamicsFn = Callable[[Any, Any, Any, Any], Any]


@dataclass(frozen=True)
class DynamicsModel:
    """A continuous-time model ``ẋ = f(x, u, θ)`` defined once for JAX and CasADi.

    ``dynamics(ops, x, u, theta)`` must use only the functions of ``ops``
    (:mod:`hypermpc.ops`) and index ``x``, ``u``, ``theta`` by integer position; it returns
    ``ops.stack([...])`` with one entry per state.

    Attributes:
        name: model name (``"pendulum"``, ...).
        states: state channels, in order.
        controls: control channels, in order.
        parameters: parameters θ, in order.
        dynamics: the single definition of ``f``.
        description: one paragraph for reports.
    """

    name: str
    states: tuple[Variable, ...]
    controls: tuple[Variable, ...]
    parameters: tuple[Parameter, ...]
    dynamics: DynamicsFn = field(repr=False)
    description: str = ""

    def __post_init__(self) -> None:
        for kind, items in (("state", self.states), ("control", self.controls),
                            ("parameter", self.parameters)):
            names = [v.name for v in items]
            if len(set(names)) != len(names):
                raise ValueError(f"model {self.name!r}: duplicate {kind} names in {names}")

    # --- sizes and names -------------------------------------------------------------
    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.controls)

    @property
    def n_params(self) -> int:
        return len(self.parameters)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.states)

    @property
    def control_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.controls)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def nominal(self) -> np.ndarray:
        """θ_init, shape ``[P]``."""
        return np.array([p.nominal for p in self.parameters], dtype=float)

    @property
    def learnable_mask(self) -> np.ndarray:
        return np.array([p.learnable for p in self.parameters], dtype=bool)

    @property
    def positive_mask(self) -> np.ndarray:
        return np.array([p.positive for p in self.parameters], dtype=bool)

    @property
    def varying_indices(self) -> tuple[int, ...]:
        """Indices of the parameters HyperPM and HyperDynamics predict over time."""
        return tuple(i for i, p in enumerate(self.parameters) if p.varies)

    @property
    def additive_mask(self) -> np.ndarray:
        return np.array([p.additive for p in self.parameters], dtype=bool)

    def parameter_index(self, name: str) -> int:
        try:
            return self.parameter_names.index(name)
        except ValueError:
            raise KeyError(
                f"model {self.name!r} has no parameter {name!r}; "
                f"its parameters are {list(self.parameter_names)}"
            ) from None

    # --- evaluation --------------------------------------------------------------------
    def check_range(self, theta: np.ndarray, where: str = "theta") -> None:
        """Raise where θ (``[P]`` or ``[N, P]``) leaves a parameter's declared range.

        Zero is accepted for a positive parameter: an oracle may switch an effect off (the
        pendulum's gear ratio is 0 while the gears are apart).

        Raises:
            ValueError: a parameter declared ``positive=True`` is negative; names it, its
                value and the first stage where it is.
        """
        arr = np.atleast_2d(np.asarray(theta, dtype=float))
        bad = np.flatnonzero(self.positive_mask & (arr < 0).any(axis=0))
        if bad.size:
            i = int(bad[0])
            stage = int(np.argmax(arr[:, i] < 0))
            at = f" at stage {stage}" if arr.shape[0] > 1 else ""
            raise ValueError(f"{where}: parameter {self.parameter_names[i]!r} of model "
                             f"{self.name!r} is declared positive, got {arr[stage, i]:g}{at}; "
                             "pass parameters within their declared range")

    def f_jax(self, x: jnp.ndarray, u: jnp.ndarray, theta: jnp.ndarray) -> jnp.ndarray:
        """ẋ for one sample: ``x [nx]``, ``u [nu]``, ``theta [P]`` -> ``[nx]`` (use vmap)."""
        return self.dynamics(JAX_OPS, x, u, theta)

    def f_casadi(self, x: Any, u: Any, theta: Any) -> Any:
        """ẋ as a CasADi expression of column vectors ``x``, ``u``, ``theta``."""
        return self.dynamics(CASADI_OPS, x, u, theta)

    def casadi_function(self, symbol: type = ca.SX) -> ca.Function:
        """``ca.Function('f', [x, u, theta], [xdot])`` built from the same definition."""
        x = symbol.sym("x", self.nx)
        u = symbol.sym("u", self.nu)
        th = symbol.sym("theta", self.n_params)
        return ca.Function(f"{self.name}_f", [x, u, th], [self.f_casadi(x, u, th)],
                           ["x", "u", "theta"], ["xdot"])

    def check_theta(self, theta: Sequence[float] | np.ndarray, where: str = "theta") -> np.ndarray:
        """Validate a user-given parameter vector and return it as an array."""
        arr = np.asarray(theta, dtype=float)
        if arr.shape != (self.n_params,):
            raise ValueError(
                f"{where}: expected {self.n_params} values for the parameters "
                f"{list(self.parameter_names)} of model {self.name!r}, got shape {arr.shape}"
            )
        return arr
