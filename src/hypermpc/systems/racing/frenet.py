"""The racing MPC's model and cost: the single-track model in the track's Frenet frame.

State ``[s, n, μ, v_x, v_y, r, ω, δ]``: arc length along the centre line (unwrapped over
laps), lateral offset (positive left), heading relative to the centre line, the
single-track model's velocities, and the wheel speed and steering angle, which follow their
references ``u = [ω_ref, δ_ref]`` through first-order lags (the paper's appendix D and the
authors' car MPC):

    ṡ = (v_x cos μ − v_y sin μ) / (1 − κ n),   ṅ = v_x sin μ + v_y cos μ,   μ̇ = r − κ ṡ,
    [v̇_x, v̇_y, ṙ] = f(v_x, v_y, r, ω, δ; θ),   ω̇ = (ω_ref − ω)/T_ω,   δ̇ = (δ_ref − δ)/T_δ.

``f`` is the predictor's model (the single-track model, or it with the residual network), so
every predictor's θ goes into the same Frenet model. The track's curvature κ at each
interval is one more stage parameter, appended by the task from the previous plan's arc
lengths (:meth:`hypermpc.systems.racing.race.Race.ocp_parameters`): the MPC treats it as
known, as acados' users do with a curvature lookup.

The lags are identified from the plant (:func:`actuator_lags`): our plant's wheel-speed
loop and servo are not the real car's, so the authors' constants would be wrong for it.

The cost is the authors' (weights in :class:`RaceWeights`): progress ``−s``, soft track
bounds ``softplus_λ``, the slip ``(ω − v_x)²``, the sideslip against the kinematic one as a
least-squares term (its Gauss–Newton Hessian keeps the QP convex), the lateral offset and
heading, and the control smoothness ``(ω_ref − ω)²``, ``(δ_ref − δ)²``. The track bounds
come in the reference row: ``x_ref[1]`` the left bound, ``x_ref[2]`` the right bound, m.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from hypermpc.models import DynamicsModel
from hypermpc.models._base import Parameter, Variable
from hypermpc.models.car import SINGLE_TRACK, WHEELBASE

__all__ = ["FRENET_STATES", "RaceWeights", "frenet_model", "actuator_lags", "stage_cost",
           "sideslip_residual", "terminal_cost", "safety_terms", "softplus"]

FRENET_STATES = ("s", "n", "mu", "v_x", "v_y", "r", "omega", "delta")
_DENOMINATOR_EPS = 0.02
"""Scale of the smooth lower bound ``ε·log(1 + exp(d/ε))`` of ``d = 1 − κ n`` (the frame is
singular at a bend's centre): equal to ``d`` to 1e-8 for ``d ≥ 0.3``, positive always."""


@dataclass(frozen=True)
class RaceWeights:
    """The racing cost's weights (the authors' car configuration; the paper's ``q_u``,
    ``q_slong``, ``q_β`` and ``α``).

    Attributes:
        progress: weight of ``−s`` per node.
        beta: the sideslip term ``q_β (β_kin − β_dyn)²``.
        n, mu: lateral offset and relative heading, squared.
        track: the soft bounds ``softplus_λ(w_left − n) + softplus_λ(w_right + n)``.
        softness: their sharpness λ [1/m].
        slip: ``(ω − v_x)²``, the longitudinal slip.
        omega_rate, delta_rate: ``(ω_ref − ω)²`` and ``(δ_ref − δ)²``.
        mu_terminal: the terminal node's extra ``μ²`` weight.
    """

    progress: float = 1.0
    beta: float = 1.0
    n: float = 0.02
    mu: float = 0.002
    track: float = 1.0
    softness: float = 200.0
    slip: float = 0.1
    omega_rate: float = 2.0
    delta_rate: float = 2.0
    mu_terminal: float = 5.0


def softplus(h, softness: float, ops=ca):
    """``log(1 + exp(−λ h))``, written so that it does not overflow far outside the bound
    (``ops``: a module or namespace with ``fmax``/``maximum``, ``fabs``/``abs``, ``log``,
    ``exp``)."""
    z = -softness * h
    fmax = getattr(ops, "fmax", None) or ops.maximum
    fabs = getattr(ops, "fabs", None) or ops.abs
    return fmax(z, 0) + ops.log(1 + ops.exp(-fabs(z)))


def _beta_kinematic(delta):
    l_r = SINGLE_TRACK.nominal[SINGLE_TRACK.parameter_index("l_r")]
    return ca.atan(ca.tan(delta) * l_r / WHEELBASE)


def sideslip_residual(x, u, r, weights: RaceWeights):
    """``√q_β (β_kin − β_dyn)``, the least-squares part of the stage cost."""
    v_x = ca.sqrt(x[3] * x[3] + 0.05 ** 2)
    return ca.sqrt(weights.beta) * (_beta_kinematic(x[7]) - ca.atan(x[4] / v_x))


def _state_terms(x, r, weights: RaceWeights):
    n, mu, v_x, omega = x[1], x[2], x[3], x[6]
    return (-weights.progress * x[0] + weights.n * n * n + weights.mu * mu * mu
            + weights.track * (softplus(r[1] - n, weights.softness)
                               + softplus(r[2] + n, weights.softness))
            + weights.slip * (omega - v_x) ** 2)


def stage_cost(x, u, r, weights: RaceWeights):
    """The stage cost without its least-squares sideslip term (CasADi)."""
    return (_state_terms(x, r, weights) + weights.omega_rate * (u[0] - x[6]) ** 2
            + weights.delta_rate * (u[1] - x[7]) ** 2)


def terminal_cost(x, r, weights: RaceWeights):
    """The terminal cost: the state terms and the extra heading weight. The sideslip term
    is left out: the solvers take the terminal cost's exact Hessian, which it would make
    indefinite."""
    return _state_terms(x, r, weights) + weights.mu_terminal * x[2] * x[2]


def safety_terms(states: np.ndarray, applied: np.ndarray, bounds: np.ndarray,
                 weights: RaceWeights) -> dict[str, np.ndarray]:
    """The safety penalty ``ℓ_s`` of the paper per control step, by term (NumPy).

    Args:
        states: ``[T, 8]`` Frenet states before each step.
        applied: ``[T, 2]`` the commands applied over each step.
        bounds: ``[T, 2]`` the left and right bounds at each step's ``s``, m.
    """
    n, v_x, v_y, omega, delta = (states[:, i] for i in (1, 3, 4, 6, 7))
    h_left, h_right = bounds[:, 0] - n, bounds[:, 1] + n
    track = weights.track * (softplus(h_left, weights.softness, np)
                             + softplus(h_right, weights.softness, np))
    l_r = SINGLE_TRACK.nominal[SINGLE_TRACK.parameter_index("l_r")]
    beta = (np.arctan(np.tan(delta) * l_r / WHEELBASE)
            - np.arctan(v_y / np.sqrt(v_x ** 2 + 0.05 ** 2)))
    return {"track": track,
            "control": (weights.omega_rate * (applied[:, 0] - omega) ** 2
                        + weights.delta_rate * (applied[:, 1] - delta) ** 2),
            "slip": weights.slip * (omega - v_x) ** 2 + weights.beta * beta ** 2}


@functools.lru_cache(maxsize=8)
def frenet_model(inner: DynamicsModel, t_omega: float, t_delta: float) -> DynamicsModel:
    """The Frenet-frame model around ``inner`` (a model of ``[v_x, v_y, r]`` under
    ``[ω, δ]``), with the curvature as its last parameter."""
    if inner.nx != 3 or inner.nu != 2:
        raise ValueError(f"the racing MPC needs a model of [v_x, v_y, r] under [omega, delta]"
                         f"; {inner.name!r} has {inner.nx} states and {inner.nu} controls")
    p = inner.n_params

    def dynamics(ops: Any, x, u, theta):
        n, mu, v_x, v_y, r = x[1], x[2], x[3], x[4], x[5]
        kappa = theta[p]
        velocity = inner.dynamics(ops, x[3:6], x[6:8], theta[:p])
        d = _DENOMINATOR_EPS * softplus(-(1 - kappa * n) / _DENOMINATOR_EPS, 1.0, ops)
        s_dot = (v_x * ops.cos(mu) - v_y * ops.sin(mu)) / d
        return ops.stack([s_dot, v_x * ops.sin(mu) + v_y * ops.cos(mu), r - kappa * s_dot,
                          velocity[0], velocity[1], velocity[2],
                          (u[0] - x[6]) / t_omega, (u[1] - x[7]) / t_delta])

    units = ("m", "m", "rad", "m/s", "m/s", "rad/s", "m/s", "rad")
    return DynamicsModel(
        name=f"frenet_{inner.name}",
        states=tuple(Variable(n, u) for n, u in zip(FRENET_STATES, units, strict=True)),
        controls=(Variable("omega_ref", "m/s"), Variable("delta_ref", "rad")),
        parameters=(*inner.parameters, Parameter(
            "kappa", "1/m", 0.0, learnable=False,
            description="the track's curvature over the interval (given by the task)")),
        dynamics=dynamics,
        description=f"{inner.name} in the track's Frenet frame with first-order actuator "
                    f"lags T_omega {t_omega:.4g} s, T_delta {t_delta:.4g} s")


@functools.lru_cache(maxsize=4)
def actuator_lags(car) -> tuple[float, float]:
    """``(T_ω, T_δ)``: first-order lags fitted to the plant's responses to a wheel-speed
    step (2 → 2.5 m/s) and a steering step (0 → 0.1 rad) after its actuation delay, by
    least squares over 0.8 s (``car``: a :class:`~hypermpc.systems.racing.plant.CarConfig`)."""
    from scipy.optimize import least_squares

    from hypermpc.systems.racing.plant import Car

    plant = Car(car)
    dt, steps = car.control_dt, round(0.8 / car.control_dt)
    times = np.arange(1, steps + 1) * dt
    lags = []
    for start, target, column in ((2.0, 2.5, 0), (0.0, 0.1, 1)):
        plant.reset(v_x=2.0)
        out = []
        for _ in range(steps):
            plant.step(*((target, 0.0) if column == 0 else (2.0, target)))
            out.append(plant.state.omega if column == 0 else plant.state.delta)
        after, measured = np.maximum(times - car.delay_s, 0.0), np.asarray(out)

        def residual(p, a=after, y=measured, s0=start, s1=target):
            return s0 + (s1 - s0) * (1 - np.exp(-a / p[0])) - y

        fit = least_squares(residual, [0.05], bounds=([1e-3], [2.0]))
        lags.append(float(fit.x[0]))
    return lags[0], lags[1]
