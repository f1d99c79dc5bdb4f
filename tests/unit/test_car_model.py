"""The F1TENTH single-track model (hypermpc.models.car): one definition, guarded, bug-free."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

from hypermpc.models import MODELS, SINGLE_TRACK
from hypermpc.models.car import (
    GRAVITY,
    MASS,
    V_EPS,
    WHEELBASE,
    axle_forces,
    front_normal_force,
)
from hypermpc.ops import JAX_OPS

M = SINGLE_TRACK
NOM = M.nominal
IDX = {n: k for k, n in enumerate(M.parameter_names)}

# the logs' ranges (reference §5.6)
LO_X, HI_X = np.array([0.25, -2.2, -2.9]), np.array([4.5, 2.4, 2.9])
LO_U, HI_U = np.array([0.2, -0.53]), np.array([5.9, 0.55])


_F_JIT = jax.jit(M.f_jax)
_JACS = [jax.jacrev(M.f_jax, argnums=k) for k in range(3)]
_GRADS = [jax.grad(lambda a, b, c: jnp.sum(M.f_jax(a, b, c) ** 2), argnums=k) for k in range(3)]


def _f(x, u, theta=NOM):
    return np.asarray(_F_JIT(jnp.asarray(x, float), jnp.asarray(u, float),
                              jnp.asarray(theta, float)))


def _forces(x, u, theta=NOM):
    out = axle_forces(JAX_OPS, jnp.asarray(x, float), jnp.asarray(u, float),
                      jnp.asarray(theta, float))
    return {k: float(v) for k, v in out.items()}


# --- an independent numpy implementation of the intended equations ---------------------
def _mf(s, b, c, d, e, e_sign=-1.0):
    """Magic Formula; e_sign=-1 is the standard form, +1 the reference code's flipped one."""
    return d * np.sin(c * np.arctan(b * s + e_sign * e * (b * s - np.arctan(b * s))))


def _reference_numpy(x, u, theta, *, rear_arm="l_r", front_arm="l_f", e_sign=-1.0):
    """ẋ by hand (reference §5.2–5.3); keyword choices reproduce the reference's bugs."""
    vx, vy, r = x
    om, de = u
    p = dict(zip(M.parameter_names, theta, strict=True))
    lr = p["l_r"]
    lf = WHEELBASE - lr
    arms = {"l_r": lr, "l_f": lf}
    vs = (vx**4 + V_EPS**4) ** 0.25  # |v_x| for v_x >= 0.25 up to 0.04 %
    a_f = np.arctan((vy + lf * r) / vs) - de
    a_r = np.arctan((vy - arms[rear_arm] * r) / vs)
    v_f = vx * np.cos(de) + (vy + arms[front_arm] * r) * np.sin(de)
    k_f = (om - v_f) / (v_f**4 + V_EPS**4) ** 0.25
    k_r = (om - vx) / vs

    def tire(alpha, kappa, side):
        q = {k: p[f"{side}_{k}"] for k in ("Sx_p", "Alpha_p", "By", "Cy", "Dy", "Ey", "Bx",
                                          "Cx", "Dx", "Ex")}
        kn = kappa / q["Sx_p"]
        an = np.degrees(alpha) / q["Alpha_p"]
        s = np.hypot(kn, an)
        muy = _mf(s * q["Alpha_p"], q["By"], q["Cy"], q["Dy"], q["Ey"], e_sign)
        mux = _mf(s * q["Sx_p"], q["Bx"], q["Cx"], q["Dx"], q["Ex"], e_sign)
        return kn / s * mux, -an / s * muy

    fzf, fzr = MASS * GRAVITY * lr / WHEELBASE, MASS * GRAVITY * lf / WHEELBASE
    mxf, myf = tire(a_f, k_f, "front")
    mxr, myr = tire(a_r, k_r, "rear")
    fxf, fyf, fxr, fyr = fzf * mxf, fzf * myf, fzr * mxr, fzr * myr
    drag = p["Cd0"] * np.tanh(vx / 0.1) + p["Cd1"] * vx + p["Cd2"] * vx**2
    dvx = (fxr + fxf * np.cos(de) - fyf * np.sin(de) - drag) / MASS + vy * r
    dvy = (fxf * np.sin(de) + fyr + fyf * np.cos(de)) / MASS - vx * r
    dr = ((fxf * np.sin(de) + fyf * np.cos(de)) * lf - fyr * lr) / p["I_z"]
    return np.array([dvx, dvy, dr])


# --- metadata --------------------------------------------------------------------------
def test_metadata_and_registration():
    assert MODELS["single_track"] is M
    assert M.state_names == ("v_x", "v_y", "r")
    assert M.control_names == ("omega", "delta")
    assert M.n_params == 25 and M.learnable_mask.all()
    e_names = {f"{a}_{e}" for a in ("front", "rear") for e in ("Ey", "Ex")}
    for p in M.parameters:
        assert p.positive == (p.name not in e_names), p.name
        assert p.unit, p.name
    # nominal = identified set (reference §5.4), E negated for the standard sign, D with the
    # constant friction 0.8 folded in
    assert_close(NOM[IDX["l_r"]], 0.17317)
    assert_close(NOM[IDX["Cd1"]], 5.9259e-4)
    assert_close(NOM[IDX["Cd2"]], 2.7609e-4)
    assert_close(NOM[IDX["rear_Ey"]], -4.28465)
    assert_close(NOM[IDX["front_Ex"]], -0.0065774)
    assert_close(NOM[IDX["front_Dy"]], 0.85324 * 0.8)
    assert_close(front_normal_force(0.15), MASS * GRAVITY * 0.15 / WHEELBASE)
    assert_close(front_normal_force(np.array([0.1, 0.2])),
                 MASS * GRAVITY * np.array([0.1, 0.2]) / WHEELBASE)


# --- one definition: JAX == CasADi -----------------------------------------------------
def test_jax_and_casadi_agree_in_float64(rng):
    f_ca = M.casadi_function()
    singular = [([0.0, 0.0, 0.0], [0.0, 0.0]), ([1e-6, 0.0, 0.0], [1e-6, 0.0]),
                ([0.0, 0.3, -0.5], [1.0, 0.2]), ([2.0, 0.0, 0.0], [2.0, 0.0])]
    cases = [(rng.uniform(LO_X, HI_X), rng.uniform(LO_U, HI_U),
              NOM * rng.uniform(0.7, 1.3, size=M.n_params)) for _ in range(200)]
    cases += [(np.array(x), np.array(u), NOM) for x, u in singular]
    for x, u, theta in cases:
        jv = np.asarray(_F_JIT(jnp.asarray(x), jnp.asarray(u), jnp.asarray(theta)))
        cv = np.asarray(f_ca(x, u, theta)).ravel()
        assert np.all(np.isfinite(jv))
        assert_close(jv, cv, rtol=1e-10, atol=1e-10, what=f"x={x}, u={u}")


# --- guards: finite values and gradients at the singular points -------------------------
@pytest.mark.parametrize("x, u", [
    ([0.0, 0.0, 0.0], [0.0, 0.0]),          # standing still
    ([0.0, 0.2, 0.5], [1.5, 0.3]),          # v_x = 0 with slip
    ([1e-6, 0.0, 0.0], [0.5, -0.2]),        # v_x = 1e-6
    ([1e-6, 1e-6, 0.0], [1e-6, 0.0]),
    ([1.7, 0.0, 0.0], [1.7, 0.0]),          # exactly zero combined slip on both axles
    ([0.3, 0.0, 0.0], [0.3, 0.0]),
], ids=["rest", "vx0-slip", "vx1e-6", "vx1e-6-noslip", "zero-slip", "zero-slip-slow"])
def test_finite_values_and_gradients_at_singular_points(x, u):
    x, u, th = jnp.asarray(x, float), jnp.asarray(u, float), jnp.asarray(NOM)
    assert np.all(np.isfinite(np.asarray(M.f_jax(x, u, th))))
    for arg in range(3):
        jac = np.asarray(_JACS[arg](x, u, th))
        assert jac.shape[0] == 3 and np.all(np.isfinite(jac)), f"argnum {arg}"
        # scalar loss gradient as used in training
        g = np.asarray(_GRADS[arg](x, u, th))
        assert np.all(np.isfinite(g)), f"grad argnum {arg}"


def test_gradients_match_finite_differences(rng):
    x = rng.uniform(LO_X, HI_X)
    u = rng.uniform(LO_U, HI_U)
    th = NOM * rng.uniform(0.8, 1.2, size=M.n_params)
    jac = np.asarray(jax.jacfwd(M.f_jax, argnums=2)(jnp.asarray(x), jnp.asarray(u),
                                                     jnp.asarray(th)))
    for k in range(M.n_params):
        h = 1e-6 * max(abs(th[k]), 1e-3)
        tp, tm = th.copy(), th.copy()
        tp[k] += h
        tm[k] -= h
        fd = (_f(x, u, tp) - _f(x, u, tm)) / (2 * h)
        assert_close(jac[:, k], fd, rtol=1e-5, atol=1e-6 * (1 + np.abs(fd).max()),
                     what=M.parameter_names[k])


def test_zero_slip_gradient_is_the_cornering_stiffness():
    # At zero slip d F_yf / d α_f = -F_zf · Dy Cy By · 180/π (linear range of the Magic
    # Formula): the ε guard must not change the slope.
    x0, u0 = jnp.array([2.0, 0.0, 0.0]), jnp.array([2.0, 0.0])
    dfy = jax.grad(lambda d: axle_forces(JAX_OPS, x0, jnp.array([2.0, d]),
                                         jnp.asarray(NOM))["F_yf"])(0.0)
    p = dict(zip(M.parameter_names, NOM, strict=True))
    stiff = front_normal_force(p["l_r"]) * p["front_Dy"] * p["front_Cy"] * p["front_By"] \
        * 180 / np.pi
    # α_f = -δ, so dF_yf/dδ = +stiffness
    assert_close(dfy, stiff, rtol=1e-8)
    assert np.all(np.isfinite(np.asarray(M.f_jax(x0, u0, jnp.asarray(NOM)))))


# --- physics ----------------------------------------------------------------------------
def test_straight_driving_without_slip_only_feels_drag():
    vx = 2.3
    f = _forces([vx, 0.0, 0.0], [vx, 0.0])
    for k in ("F_xf", "F_yf", "F_xr", "F_yr"):
        assert f[k] == 0.0, k
    p = dict(zip(M.parameter_names, NOM, strict=True))
    drag = p["Cd0"] * np.tanh(vx / 0.1) + p["Cd1"] * vx + p["Cd2"] * vx**2
    assert_close(f["F_drag"], drag)
    xdot = _f([vx, 0.0, 0.0], [vx, 0.0])
    assert_close(xdot, [-drag / MASS, 0.0, 0.0], atol=1e-15)


def test_positive_steering_turns_left():
    x, u = [2.0, 0.0, 0.0], [2.0, 0.2]
    f = _forces(x, u)
    assert f["alpha_f"] < 0 and f["F_yf"] > 0  # lateral force opposes the slip angle
    xdot = _f(x, u)
    assert xdot[2] > 0 and xdot[1] > 0
    # mirror symmetry: negative steering gives the mirrored motion
    assert_close(_f(x, [2.0, -0.2]), xdot * np.array([1, -1, -1]), rtol=1e-12)


def test_lateral_slip_is_opposed():
    # sliding to the left (v_y > 0) gives rightward tyre forces on both axles
    f = _forces([2.0, 0.3, 0.0], [2.0, 0.0])
    assert f["F_yf"] < 0 and f["F_yr"] < 0
    assert _f([2.0, 0.3, 0.0], [2.0, 0.0])[1] < 0


def test_wheel_speed_above_ground_speed_accelerates():
    vx = 1.5
    assert _f([vx, 0.0, 0.0], [vx + 0.3, 0.0])[0] > 0
    assert _f([vx, 0.0, 0.0], [vx - 0.3, 0.0])[0] < -1e-3  # braking
    f = _forces([vx, 0.0, 0.0], [vx + 0.3, 0.0])
    assert f["F_xr"] > 0 and f["F_xf"] > 0 and f["kappa_r"] > 0


def test_load_transfer_through_l_r():
    f = _forces([2.0, 0.0, 0.0], [2.0, 0.0], NOM)
    assert_close(f["F_zf"] + f["F_zr"], MASS * GRAVITY)
    assert_close(f["F_zf"], front_normal_force(NOM[IDX["l_r"]]))


# --- the reference code's bugs are not present ------------------------------------------
@pytest.fixture
def bug_probe():
    # l_r far from l_f so that the lr/lf swaps show; yawing and steering, combined slip
    th = NOM.copy()
    th[IDX["l_r"]] = 0.10  # l_f = 0.23
    return np.array([2.0, 0.15, 1.2]), np.array([2.3, 0.25]), th


def test_matches_hand_written_equations(bug_probe, rng):
    x, u, th = bug_probe
    assert_close(_f(x, u, th), _reference_numpy(x, u, th), rtol=1e-12)
    for _ in range(20):
        x = rng.uniform(LO_X, HI_X)
        u = rng.uniform(LO_U, HI_U)
        th = NOM * rng.uniform(0.7, 1.3, size=M.n_params)
        assert_close(_f(x, u, th), _reference_numpy(x, u, th), rtol=1e-9, atol=1e-12)


def test_rear_slip_angle_uses_l_r(bug_probe):
    x, u, th = bug_probe
    f = _forces(x, u, th)
    vs = (x[0] ** 4 + V_EPS**4) ** 0.25
    assert_close(f["alpha_r"], np.arctan((x[1] - 0.10 * x[2]) / vs))
    # changing l_r changes the rear slip angle as atan((v_y - l_r r)/v_x)
    th2 = th.copy()
    th2[IDX["l_r"]] = 0.2
    assert_close(_forces(x, u, th2)["alpha_r"], np.arctan((x[1] - 0.2 * x[2]) / vs))
    buggy = _reference_numpy(x, u, th, rear_arm="l_f")
    assert np.abs(_f(x, u, th) - buggy).max() > 1e-2


def test_front_wheel_speed_uses_l_f(bug_probe):
    x, u, th = bug_probe
    f = _forces(x, u, th)
    assert_close(f["v_f"], x[0] * np.cos(u[1]) + (x[1] + 0.23 * x[2]) * np.sin(u[1]))
    buggy = _reference_numpy(x, u, th, front_arm="l_r")
    assert np.abs(_f(x, u, th) - buggy).max() > 1e-2


def test_magic_formula_has_the_standard_sign(bug_probe):
    x, u, th = bug_probe
    # with the reference's identified E_ref = -E_std, the flipped formula gives the same
    # curve: the sign fix does not change the nominal behaviour ...
    th_ref = th.copy()
    for k in ("front_Ey", "front_Ex", "rear_Ey", "rear_Ex"):
        th_ref[IDX[k]] = -th[IDX[k]]
    assert_close(_f(x, u, th), _reference_numpy(x, u, th_ref, e_sign=+1.0), rtol=1e-12)
    # ... but the model is the standard form, not the flipped one
    buggy = _reference_numpy(x, u, th, e_sign=+1.0)
    assert np.abs(_f(x, u, th) - buggy).max() > 1e-2
    # a larger (standard) E lowers the Magic-Formula argument (C < 1 here): less force
    th_e = th.copy()
    th_e[IDX["front_Ey"]] = 0.5
    big_slip = ([2.0, 0.0, 0.0], [2.0, 0.5])
    assert _forces(*big_slip, th_e)["F_yf"] < _forces(*big_slip, th)["F_yf"]
