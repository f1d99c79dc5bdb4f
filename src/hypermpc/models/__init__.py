"""Analytic dynamics models, each defined once for JAX and CasADi."""

from hypermpc.models._base import DynamicsModel, Parameter, Variable
from hypermpc.models.car import SINGLE_TRACK
from hypermpc.models.pendulum import PENDULUM, PENDULUM_MPC

MODELS = {m.name: m for m in (PENDULUM, PENDULUM_MPC, SINGLE_TRACK)}
"""Built-in models by name."""


def get_model(name: str) -> DynamicsModel:
    """Look up a built-in model by name, with a helpful error."""
    try:
        return MODELS[name]
    except KeyError:
        raise KeyError(f"unknown model {name!r}; built-in models are {sorted(MODELS)}") from None


__all__ = ["DynamicsModel", "Parameter", "Variable", "PENDULUM", "PENDULUM_MPC", "SINGLE_TRACK",
           "MODELS", "get_model"]
