"""The rigid-body quadrotor carrying a payload on a rope (appendix C.3), one definition.

State ``x = [p (3, world), q (4, w-x-y-z, body→world), v (3, world), ω (3, body)]``,
control ``u`` = the four rotor thrusts (N). With the rotation ``R(q)`` (normalised inside,
the ``2/|q|²`` form, so RK4's drift of ``|q|`` does not scale the thrust)::

    ṗ = v
    q̇ = ½ q ⊗ (0, ω)
    v̇ = −g e_z + R(q) e_z Ct Σu / m − Db v / m + f / m
    ω̇ = J⁻¹ (M − ω × J ω),  M = Ct [a_r (−u1+u2+u3−u4), a_p (u1+u2−u3−u4), 0]
                               + [0, 0, Cd (u1−u2+u3−u4)]

Rotors 1–4 sit at (x, y) = (−a_p, −a_r), (−a_p, a_r), (a_p, a_r), (a_p, −a_r) around the
centre of mass with yaw-torque signs +, −, +, − (our MuJoCo scene). The parameters the
predictors may vary are the three world-frame forces ``f`` (the paper's additional frame
forces, Sec. 4.3: additive, zero-centred, bounded by Δ_max newtons); drag, thrust and yaw
coefficients and inertias are learnable in the constant fit only; the mass is the vehicle
plus the payload (the oracle sets the vehicle's alone and feeds the true rope force as
``f``). Why the drag acts on all three velocity components and the arms differ per axis
(the authors' code: horizontal drag, one arm of 0.228 m): ``docs/drone.md``.
"""

from __future__ import annotations

from hypermpc.models._base import DynamicsModel, Parameter, Variable

__all__ = ["QUADROTOR", "GRAVITY", "ROLL_ARM", "PITCH_ARM", "VEHICLE_MASS", "PAYLOAD_MASS",
           "YAW_COEFFICIENT"]

GRAVITY = 9.81
"""m/s², MuJoCo's default gravity (the simulator's)."""
ROLL_ARM = 0.18
"""Lever arm of the rotors about the body x axis, m (|y| of the rotors)."""
PITCH_ARM = 0.14
"""Lever arm of the rotors about the body y axis, m (|x| of the rotors)."""
VEHICLE_MASS = 1.325
"""kg (the paper, Sec. 4.3)."""
PAYLOAD_MASS = 0.5
"""kg (the paper, Sec. 4.3)."""
YAW_COEFFICIENT = 0.0201
"""Yaw torque per newton of thrust, m: the MuJoCo Menagerie X2's value (docs/drone.md)."""

_PARAMETERS = (
    Parameter("m", "kg", VEHICLE_MASS + PAYLOAD_MASS, learnable=False, positive=True,
              description="mass moved by the thrust: vehicle + payload"),
    Parameter("Db", "N s/m", 0.2, positive=True, varies=False, description="linear drag"),
    Parameter("Cd", "m", YAW_COEFFICIENT, positive=True, varies=False,
              description="yaw torque per newton of thrust"),
    Parameter("Ct", "-", 1.0, positive=True, varies=False, description="thrust gain"),
    Parameter("Jx", "kg m^2", 0.0364, positive=True, varies=False, description="inertia x"),
    Parameter("Jy", "kg m^2", 0.0252, positive=True, varies=False, description="inertia y"),
    Parameter("Jz", "kg m^2", 0.0605, positive=True, varies=False, description="inertia z"),
    Parameter("fx", "N", 0.0, additive=True, description="additional world-frame force x"),
    Parameter("fy", "N", 0.0, additive=True, description="additional world-frame force y"),
    Parameter("fz", "N", 0.0, additive=True, description="additional world-frame force z"),
)
"""Nominal values: the scene's mass, geometry and inertia (from its geoms), a rough drag."""


def _quadrotor(ops, x, u, theta):
    m, db, cd, ct = theta[0], theta[1], theta[2], theta[3]
    jx, jy, jz, fx, fy, fz = theta[4], theta[5], theta[6], theta[7], theta[8], theta[9]
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    vx, vy, vz, wx, wy, wz = x[7], x[8], x[9], x[10], x[11], x[12]
    s = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
    thrust = ct * (u[0] + u[1] + u[2] + u[3]) / m
    # the body z axis in the world: the third column of R(q)
    ax = thrust * s * (qx * qz + qw * qy) - db * vx / m + fx / m
    ay = thrust * s * (qy * qz - qw * qx) - db * vy / m + fy / m
    az = thrust * (1.0 - s * (qx * qx + qy * qy)) - GRAVITY - db * vz / m + fz / m
    mx = ct * ROLL_ARM * (-u[0] + u[1] + u[2] - u[3])
    my = ct * PITCH_ARM * (u[0] + u[1] - u[2] - u[3])
    mz = cd * (u[0] - u[1] + u[2] - u[3])
    return ops.stack([
        vx, vy, vz,
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        ax, ay, az,
        (mx - (jz - jy) * wy * wz) / jx,
        (my - (jx - jz) * wz * wx) / jy,
        (mz - (jy - jx) * wx * wy) / jz,
    ])


def _variable(name: str, unit: str, description: str, feature: bool = True) -> Variable:
    return Variable(name, unit, description=description, feature=feature)


QUADROTOR = DynamicsModel(
    name="quadrotor",
    states=(*(_variable(n, "m", f"{n} position of the centre of mass", feature=False)
              for n in "xyz"),
            *(_variable(f"q{c}", "-", f"attitude quaternion {c}") for c in "wxyz"),
            *(_variable(f"v{c}", "m/s", f"world-frame velocity {c}") for c in "xyz"),
            *(_variable(f"b{c}", "rad/s", f"body-frame angular velocity {c}") for c in "xyz")),
    controls=tuple(Variable(f"t{k}", "N", description=f"thrust of rotor {k}")
                   for k in range(1, 5)),
    parameters=_PARAMETERS,
    dynamics=_quadrotor,
    description="Rigid-body quadrotor (13 states with a unit quaternion, four thrusts) whose "
    "predicted parameters are three additional world-frame forces.",
)
