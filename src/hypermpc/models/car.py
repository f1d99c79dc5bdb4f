"""The F1TENTH single-track (bicycle) model with a combined-slip Magic Formula (appendix D.2).

State ``x = [v_x, v_y, r]`` (body-frame velocities and yaw rate), control
``u = [omega, delta]`` (wheel speed × tyre radius, steering angle). The equations follow
the authors' code with its bugs fixed:

* the rear slip angle uses ``l_r`` (the reference used ``l_f``, marked FIXME there);
* the front wheel's longitudinal speed uses ``l_f`` (the reference used ``l_r``);
* the Magic Formula has the standard sign ``B s - E (B s - atan B s)`` (the reference
  flipped ``E``). The nominal ``E`` values are the reference's negated, ``E_std = -E_ref``,
  so that the identified curve shapes are unchanged.

The reference's friction "state" (constant 0.8 in every log, derivative 0) is not modelled:
it only scales all tyre forces, so it is folded into the peak factors ``D``. The nominal
``D`` values are therefore the identified ones times 0.8 (:data:`REFERENCE_FRICTION`), which
makes the nominal forces equal to the reference's identified model (minus the bugs). The
five wheel-speed parameters of the reference (``I_e, K_fi, b1, b0, R``) have no effect on
its dynamics and are left out.

Singularities are guarded so that values *and* gradients stay finite everywhere (the combined
slip's ``κ_n/S`` is 0/0 at zero slip):

* velocities in denominators (slip angles and slip ratios) are replaced by the smooth
  magnitude ``v_safe = (v⁴ + v_eps⁴)^(1/4)`` with ``v_eps = 0.05 m/s``. It equals ``|v|`` (the
  standard ``|V_cx|`` of Pacejka's slip definitions) to within 0.1 % for ``|v| >= 0.2 m/s``
  and 0.04 % at the logs' minimum ``v_x = 0.25 m/s``, so it only changes the model below
  ≈ 0.2 m/s, where slip is ill-defined anyway; its derivative is 0 at ``v = 0``;
* the combined slip is ``S = sqrt(κ_n² + α_n² + ε²)`` with ``ε = 1e-6``; ``(α_n/S) μ(S)`` is a
  smooth function of the slips (``μ`` is odd in ``S``), so forces are 0 with a finite
  slope at zero slip.

The model is meant for forward driving (``v_x > 0``), like the logs.
"""

from __future__ import annotations

from typing import Any

from hypermpc.models._base import DynamicsModel, Parameter, Variable

__all__ = [
    "SINGLE_TRACK",
    "MASS",
    "WHEELBASE",
    "GRAVITY",
    "REFERENCE_FRICTION",
    "V_EPS",
    "SLIP_EPS",
    "DRAG_SIGN_SCALE",
    "front_normal_force",
    "axle_forces",
]

MASS = 5.1
"""Vehicle mass m [kg] (known, the paper's appendix D.2; the authors' value)."""
WHEELBASE = 0.33
"""Wheelbase L = l_f + l_r [m] (known, the paper's appendix D.2; the authors' value)."""
GRAVITY = 9.81
"""Gravitational acceleration g [m/s²]."""
REFERENCE_FRICTION = 0.8
"""The reference's constant friction multiplier, folded into the nominal ``D`` values."""
V_EPS = 0.05
"""Smooth lower bound of speeds in denominators [m/s] (see the module docstring)."""
SLIP_EPS = 1e-6
"""Regulariser of the combined slip ``S`` [-]: keeps ``α_n/S`` and ``κ_n/S`` finite at 0."""
DRAG_SIGN_SCALE = 0.1
"""Speed scale [m/s] of ``tanh(v_x / 0.1)``, the smooth sign(v_x) of the Coulomb drag."""

# Identified values hard-coded in the authors' run_mpc_car.py.
_VEHICLE = (
    Parameter("I_z", "kg m^2", 0.14583, positive=True, description="yaw moment of inertia"),
    Parameter("l_r", "m", 0.17317, positive=True,
              description="distance centre of gravity -> rear axle (l_f = L - l_r)"),
    Parameter("Cd0", "N", 8.4770e-4, positive=True, description="constant (Coulomb) drag"),
    Parameter("Cd1", "N s/m", 5.9259e-4, positive=True, description="linear drag"),
    Parameter("Cd2", "N s^2/m^2", 2.7609e-4, positive=True, description="quadratic drag"),
)

# name, unit, front identified, rear identified, positive, description. E: E_std = -E_ref
# (standard Magic-Formula sign); D: D_ref * 0.8 (the friction multiplier folded in).
_TIRE = (
    ("Sx_p", "-", 0.12260, 0.13232, True, "slip-ratio normalisation κ_n = κ / Sx_p"),
    ("Alpha_p", "deg", 8.15644, 7.55768, True, "slip-angle normalisation α_n = α_deg / Alpha_p"),
    ("By", "1/deg", 0.057084, 0.069187, True, "lateral stiffness factor B"),
    ("Cy", "-", 0.58888, 0.59321, True, "lateral shape factor C"),
    ("Dy", "-", 0.85324 * REFERENCE_FRICTION, 0.86027 * REFERENCE_FRICTION, True,
     "lateral peak friction coefficient D (friction 0.8 folded in)"),
    ("Ey", "-", -0.23114, -4.28465, False, "lateral curvature factor E (standard sign)"),
    ("Bx", "-", 2.83313, 4.67455, True, "longitudinal stiffness factor B"),
    ("Cx", "-", 0.68991, 1.57920, True, "longitudinal shape factor C"),
    ("Dx", "-", 0.80986 * REFERENCE_FRICTION, 0.85531 * REFERENCE_FRICTION, True,
     "longitudinal peak friction coefficient D (friction 0.8 folded in)"),
    ("Ex", "-", -0.0065774, -7.29611, False, "longitudinal curvature factor E (standard sign)"),
)
_N_TIRE = len(_TIRE)


def _tire_parameters(axle: str, column: int) -> tuple[Parameter, ...]:
    # column 2 = front identified value, 3 = rear identified value of _TIRE's rows
    return tuple(
        Parameter(f"{axle}_{row[0]}", row[1], row[column], positive=row[4],
                  description=f"{axle} tyre: {row[5]}")
        for row in _TIRE
    )


_PARAMETERS = (*_VEHICLE, *_tire_parameters("front", 2), *_tire_parameters("rear", 3))
_FRONT0 = len(_VEHICLE)
_REAR0 = _FRONT0 + _N_TIRE


def front_normal_force(l_r: Any) -> Any:
    """Static front-axle normal load ``F_zf = m g l_r / L`` [N].

    Args:
        l_r: distance from the centre of gravity to the rear axle [m]; a float or an array
            of any shape (e.g. a predicted trajectory ``[H]``).

    Returns:
        ``F_zf`` [N], same shape as ``l_r``. With a time-varying ``l_r`` this is the load
        transfer HyperPM models (the paper's interpretability section).
    """
    return MASS * GRAVITY * l_r / WHEELBASE


def _v_safe(ops: Any, v: Any) -> Any:
    # Smooth |v| bounded below by V_EPS (module docstring); 4-norm so that it departs from
    # |v| only well below 0.2 m/s, with zero slope at v = 0 (finite gradients).
    return ops.sqrt(ops.sqrt(v * v * v * v + V_EPS**4))


def _magic_formula(ops: Any, s: Any, b: Any, c: Any, d: Any, e: Any) -> Any:
    # Standard sign (the authors' code flips E: a bug, not copied).
    bs = b * s
    return d * ops.sin(c * ops.atan(bs - e * (bs - ops.atan(bs))))


def _tire(ops: Any, alpha: Any, kappa: Any, theta: Any, i0: int) -> tuple[Any, Any]:
    """Normalised combined-slip friction coefficients ``(μ_x, μ_y)`` of one tyre (authors' model).

    ``μ_y`` has the sign that *opposes* the slip angle (the reference returns ``-μy_raw``).
    """
    sx_p, alpha_p = theta[i0], theta[i0 + 1]
    by, cy, dy, ey = theta[i0 + 2], theta[i0 + 3], theta[i0 + 4], theta[i0 + 5]
    bx, cx, dx, ex = theta[i0 + 6], theta[i0 + 7], theta[i0 + 8], theta[i0 + 9]
    kappa_n = kappa / sx_p
    alpha_n = alpha * (180.0 / ops.pi) / alpha_p
    s = ops.sqrt(kappa_n * kappa_n + alpha_n * alpha_n + SLIP_EPS**2)
    mu_y = _magic_formula(ops, s * alpha_p, by, cy, dy, ey)
    mu_x = _magic_formula(ops, s * sx_p, bx, cx, dx, ex)
    return (kappa_n / s) * mu_x, -(alpha_n / s) * mu_y


def axle_forces(ops: Any, x: Any, u: Any, theta: Any) -> dict[str, Any]:
    """Tyre forces, drag, slips and loads of the single-track model for one sample.

    Args:
        ops: :data:`hypermpc.ops.JAX_OPS` or :data:`hypermpc.ops.CASADI_OPS`.
        x: state ``[3]`` = ``[v_x (m/s), v_y (m/s), r (rad/s)]``.
        u: control ``[2]`` = ``[omega (m/s), delta (rad)]``.
        theta: parameters ``[25]`` in the order of ``SINGLE_TRACK.parameters``.

    Returns:
        Scalars by name: ``F_xf, F_yf, F_xr, F_yr`` (tyre frame of each axle) and
        ``F_drag`` [N]; ``F_zf, F_zr`` [N]; ``alpha_f, alpha_r`` [rad]; ``kappa_f,
        kappa_r`` [-]; ``v_f`` [m/s], the front wheel's longitudinal speed; ``l_f`` [m].
    """
    v_x, v_y, r = x[0], x[1], x[2]
    omega, delta = u[0], u[1]
    l_r = theta[1]
    l_f = WHEELBASE - l_r
    cd0, cd1, cd2 = theta[2], theta[3], theta[4]

    # Static normal loads; a time-varying l_r models load transfer.
    f_zf = MASS * GRAVITY * l_r / WHEELBASE
    f_zr = MASS * GRAVITY * l_f / WHEELBASE

    vx_safe = _v_safe(ops, v_x)
    sin_d, cos_d = ops.sin(delta), ops.cos(delta)
    alpha_f = ops.atan((v_y + l_f * r) / vx_safe) - delta
    alpha_r = ops.atan((v_y - l_r * r) / vx_safe)  # l_r: the reference's l_f is a BUG
    v_f = v_x * cos_d + (v_y + l_f * r) * sin_d  # l_f: the reference's l_r is a BUG
    kappa_f = (omega - v_f) / _v_safe(ops, v_f)
    kappa_r = (omega - v_x) / vx_safe

    mux_f, muy_f = _tire(ops, alpha_f, kappa_f, theta, _FRONT0)
    mux_r, muy_r = _tire(ops, alpha_r, kappa_r, theta, _REAR0)
    # Smooth sign for the Coulomb drag (reference: sign(v_x)).
    f_drag = cd0 * ops.tanh(v_x / DRAG_SIGN_SCALE) + cd1 * v_x + cd2 * v_x * v_x
    return {
        "F_xf": f_zf * mux_f, "F_yf": f_zf * muy_f,
        "F_xr": f_zr * mux_r, "F_yr": f_zr * muy_r,
        "F_drag": f_drag, "F_zf": f_zf, "F_zr": f_zr,
        "alpha_f": alpha_f, "alpha_r": alpha_r, "kappa_f": kappa_f, "kappa_r": kappa_r,
        "v_f": v_f, "l_f": l_f,
    }


def _single_track(ops: Any, x: Any, u: Any, theta: Any) -> Any:
    v_x, v_y, r = x[0], x[1], x[2]
    delta = u[1]
    i_z, l_r = theta[0], theta[1]
    f = axle_forces(ops, x, u, theta)
    sin_d, cos_d = ops.sin(delta), ops.cos(delta)
    # Front forces rotated from the wheel frame into the body frame.
    fx_front = f["F_xf"] * cos_d - f["F_yf"] * sin_d
    fy_front = f["F_xf"] * sin_d + f["F_yf"] * cos_d
    dv_x = (f["F_xr"] + fx_front - f["F_drag"]) / MASS + v_y * r
    dv_y = (fy_front + f["F_yr"]) / MASS - v_x * r
    dr = (fy_front * f["l_f"] - f["F_yr"] * l_r) / i_z
    return ops.stack([dv_x, dv_y, dr])


SINGLE_TRACK = DynamicsModel(
    name="single_track",
    states=(
        Variable("v_x", "m/s", description="longitudinal body-frame velocity"),
        Variable("v_y", "m/s", description="lateral body-frame velocity"),
        Variable("r", "rad/s", description="yaw rate"),
    ),
    controls=(
        Variable("omega", "m/s", description="wheel speed times tyre radius"),
        Variable("delta", "rad", description="steering angle"),
    ),
    parameters=_PARAMETERS,
    dynamics=_single_track,
    description="F1TENTH single-track model with combined-slip Magic-Formula tyres and drag; "
    "x = [v_x, v_y, r], u = [omega, delta]; m, L, g known; the reference code's slip and "
    "Magic-Formula sign bugs fixed.",
)
