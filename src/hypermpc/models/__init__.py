"""Analytic dynamics models, each defined once for JAX and CasADi, and their registry."""

from hypermpc.models._base import DynamicsModel, Parameter, Variable
from hypermpc.models.car import SINGLE_TRACK
from hypermpc.models.pendulum import PENDULUM, PENDULUM_MPC
from hypermpc.models.quadrotor import QUADROTOR
from hypermpc.models.registry import (
    MODELS,
    ModelError,
    get_model,
    model_reference,
    register_model,
    resolve_model,
)

for _model in (PENDULUM, PENDULUM_MPC, SINGLE_TRACK, QUADROTOR):
    register_model(_model)

__all__ = ["DynamicsModel", "Parameter", "Variable", "PENDULUM", "PENDULUM_MPC", "SINGLE_TRACK",
           "QUADROTOR",
           "MODELS", "ModelError", "get_model", "register_model", "resolve_model",
           "model_reference"]
