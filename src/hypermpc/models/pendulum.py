"""The paper's pendulum model (appendix B.1) and its MPC variant with torque as a state.

A uniform rod of mass ``m`` and length ``l`` pivoting at one end (``I = m l² / 3``),
viscous friction ``b``, Coulomb friction ``f`` with a smooth sign ``tanh(30 q̇)`` and a gear
ratio ``gr`` between the motor torque and the link. ``q = 0`` hangs down, ``q = π`` is
upright. The gear ratio is the parameter through which HyperPM (and the oracle) can model
the torque loss while the gears of the backlash are out of contact.
"""

from __future__ import annotations

from hypermpc.models._base import DynamicsModel, Parameter, Variable

__all__ = ["PENDULUM", "PENDULUM_MPC", "GRAVITY", "COULOMB_SLOPE"]

GRAVITY = 9.81
"""m/s², as in the reference model."""
COULOMB_SLOPE = 30.0
"""Slope of the ``tanh`` that smooths sign(q̇) in the Coulomb friction term."""

_PARAMETERS = (
    Parameter("m", "kg", 1.0, positive=True, description="link mass"),
    Parameter("l", "m", 1.0, positive=True, description="link length"),
    Parameter("b", "N m s/rad", 0.2, positive=True, description="viscous friction"),
    Parameter("f", "N m", 0.001, positive=True, description="Coulomb friction"),
    Parameter("gr", "-", 1.0, positive=True, description="gear ratio motor -> link"),
)
"""Nominal values are the reference's initial guesses, deliberately not the simulator's."""


def _acceleration(ops, q, dq, tau, theta):
    m, l, b, f, gr = theta[0], theta[1], theta[2], theta[3], theta[4]
    tau_eff = gr * tau - b * dq - f * ops.tanh(COULOMB_SLOPE * dq)
    return (3.0 * GRAVITY / (2.0 * l)) * ops.sin(q - ops.pi) + 3.0 / (m * l * l) * tau_eff


def _pendulum(ops, x, u, theta):
    return ops.stack([x[1], _acceleration(ops, x[0], x[1], u[0], theta)])


def _pendulum_mpc(ops, x, u, theta):
    return ops.stack([x[1], _acceleration(ops, x[0], x[1], x[2], theta), u[0]])


_Q = Variable("q", "rad", angle=True, description="link angle, 0 = hanging down")
_DQ = Variable("dq", "rad/s", description="link angular velocity")
_TAU = Variable("tau", "N m", description="motor torque")

PENDULUM = DynamicsModel(
    name="pendulum",
    states=(_Q, _DQ),
    controls=(_TAU,),
    parameters=_PARAMETERS,
    dynamics=_pendulum,
    description="Uniform-rod pendulum with viscous and smoothed Coulomb friction and a gear "
    "ratio; x = [q, dq], u = [tau].",
)

PENDULUM_MPC = DynamicsModel(
    name="pendulum_mpc",
    states=(_Q, _DQ, _TAU),
    controls=(Variable("dtau", "N m/s", description="torque rate"),),
    parameters=_PARAMETERS,
    dynamics=_pendulum_mpc,
    description="The pendulum with the motor torque as a state: x = [q, dq, tau], "
    "u = [dtau/dt] (the MPC penalises and bounds the torque rate).",
)
