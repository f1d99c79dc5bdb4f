"""Tiny operations namespaces so that one model definition runs under JAX and CasADi.

A dynamics model is written once as ``f(ops, x, u, theta)``. ``x``, ``u`` and ``theta`` are
indexable vectors (a JAX array or a CasADi column); the function uses only the functions
below, so JAX (training: batched with ``vmap``, differentiable) and CasADi (MPC) evaluate
the *same* code. Add an operation here, to both namespaces, before using it in a model.
"""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import jax.numpy as jnp
import numpy as np

__all__ = ["JAX_OPS", "CASADI_OPS"]


def _ca_stack(items):
    return ca.vertcat(*items)


def _ca_sum(items):
    total = items[0]
    for item in items[1:]:
        total = total + item
    return total


JAX_OPS = SimpleNamespace(
    name="jax",
    pi=np.pi,
    sin=jnp.sin,
    cos=jnp.cos,
    tan=jnp.tan,
    tanh=jnp.tanh,
    atan=jnp.arctan,
    atan2=jnp.arctan2,
    exp=jnp.exp,
    log=jnp.log,
    sqrt=jnp.sqrt,
    abs=jnp.abs,
    maximum=jnp.maximum,
    minimum=jnp.minimum,
    where=jnp.where,
    stack=jnp.stack,
    sum=lambda items: sum(items[1:], items[0]),
    matvec=lambda a, v: a @ v,
    matrix=lambda vec, rows, cols: vec.reshape(rows, cols),
)
"""JAX operations: ``stack`` builds a 1-D array; ``matrix`` reshapes row-major."""

CASADI_OPS = SimpleNamespace(
    name="casadi",
    pi=np.pi,
    sin=ca.sin,
    cos=ca.cos,
    tan=ca.tan,
    tanh=ca.tanh,
    atan=ca.atan,
    atan2=ca.atan2,
    exp=ca.exp,
    log=ca.log,
    sqrt=ca.sqrt,
    abs=ca.fabs,
    maximum=ca.fmax,
    minimum=ca.fmin,
    where=ca.if_else,
    stack=_ca_stack,
    sum=_ca_sum,
    matvec=lambda a, v: ca.mtimes(a, v),
    matrix=lambda vec, rows, cols: ca.reshape(vec, cols, rows).T,
)
"""CasADi operations: ``stack`` builds a column; ``matrix`` reshapes row-major."""
