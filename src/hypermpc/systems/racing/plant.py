"""The simulated car the racing MPC drives: slipx's double-track tier as the lab car.

The plant is richer than the single-track model the MPC predicts with
(:data:`hypermpc.models.car.SINGLE_TRACK`, static axle loads, no actuators), in exactly the
ways HyperPM is meant to anticipate:

* **load transfer**, longitudinal and lateral, quasi-static on four contact patches, with a
  load-sensitive friction coefficient (a loaded tyre grips less per newton);
* **tyres** with combined slip on a friction ellipse and a relaxation length (the lateral
  force lags the slip angle);
* **actuators**: a second-order, rate-limited steering servo; an electric drivetrain (both
  axles driven, open differentials, a current-limited motor whose torque falls with speed,
  motor braking); a wheel-speed loop that turns the commanded wheel speed into a torque
  demand, as the car's speed controller does; an actuation delay.

The car's mass, wheelbase, centre of gravity and yaw inertia are the identified lab car's
(the values of :mod:`hypermpc.models.car`); the tyres are slipx's reduced Magic Formula
fitted to the identified lateral curves of the same module (:func:`fit_tyre`), so at the
static loads the plant's pure lateral grip is the MPC model's. What the logs cannot identify
(the centre of gravity's height, the track width, the load sensitivity, the relaxation
length, the servo and the drivetrain) are :class:`CarConfig` fields with stated defaults.

**slipx's lateral load transfer is computed from the accelerations of a first force pass at
the static loads** (its fixed two-pass closure of the load ↔ force loop): the reported
transfer is exactly ``m a_y⁽¹⁾ h / t``, and the final forces, evaluated at those loads, give
a slightly different ``a_y``. The difference is the closure's one-pass error; it grows with
the steering angle and the spread of slip angles across an axle
(``tests/unit/test_racing_plant.py`` measures it). The ground truth this module reports is
the loads the tyres were evaluated at (:attr:`Hidden.fz`), which is what the plant's
physics did.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from hypermpc.errors import ConfigError
from hypermpc.models.car import MASS, SINGLE_TRACK, WHEELBASE
from hypermpc.systems._physics import check_positive, substeps

__all__ = ["TyreFit", "CarConfig", "CarState", "Hidden", "Car", "fit_tyre", "identified_mu_y",
           "plant_mu_y", "static_tyre_load", "FIT_SLIP_RANGE", "PLANT_GRAVITY"]

PLANT_GRAVITY = 9.80665
"""slipx's gravitational acceleration [m/s²] (standard gravity; the MPC's model uses 9.81)."""

FIT_SLIP_RANGE = 1.0
"""Slip angles ``0 … 1 rad`` over which the plant's tyre is fitted to the identified curve
(the logs' front slip angles stay below it in 99 % of the samples)."""

_NOMINAL = {p.name: p.nominal for p in SINGLE_TRACK.parameters}


def identified_mu_y(axle: str, alpha) -> np.ndarray:
    """The identified pure lateral friction coefficient ``μ_y(α)`` of an axle's tyre
    (:mod:`hypermpc.models.car`, κ = 0, the magnitude, positive for positive ``α`` [rad])."""
    b, c, d, e = (_NOMINAL[f"{axle}_{k}y"] for k in "BCDE")
    bs = b * np.degrees(np.asarray(alpha, float))
    return d * np.sin(c * np.arctan(bs - e * (bs - np.arctan(bs))))


def _identified_mu_x(axle: str, kappa) -> np.ndarray:
    b, c, d, e = (_NOMINAL[f"{axle}_{k}x"] for k in "BCDE")
    bs = b * np.asarray(kappa, float)
    return d * np.sin(c * np.arctan(bs - e * (bs - np.arctan(bs))))


@dataclass(frozen=True)
class TyreFit:
    """slipx's reduced Magic Formula for one tyre, ``μ_y(α) = μ_y0 sin(C atan(Bα − E(Bα −
    atan Bα)))`` with ``B = c_alpha / (C μ_y0 F_z,static)``.

    Attributes:
        mu_y0: peak lateral friction coefficient at the static load [-].
        shape_c: shape factor C (slipx requires C > 1) [-].
        curvature_e: curvature factor E (< 1) [-].
        b: stiffness factor B per radian of slip angle [1/rad].
        mu_x0: peak longitudinal friction coefficient at the static load [-].
        c_kappa: longitudinal slip stiffness of one tyre at its static load [N per unit slip].
    """

    mu_y0: float
    shape_c: float
    curvature_e: float
    b: float
    mu_x0: float
    c_kappa: float

    def mu_y(self, alpha) -> np.ndarray:
        """The pure lateral friction coefficient at slip angle ``alpha`` [rad]."""
        bs = self.b * np.asarray(alpha, float)
        return self.mu_y0 * np.sin(self.shape_c * np.arctan(
            bs - self.curvature_e * (bs - np.arctan(bs))))


def static_tyre_load(axle: str, l_r: float = _NOMINAL["l_r"]) -> float:
    """The plant's static normal load on one tyre of ``axle`` [N]."""
    share = l_r if axle == "front" else WHEELBASE - l_r
    return 0.5 * MASS * PLANT_GRAVITY * share / WHEELBASE


@functools.cache
def fit_tyre(axle: str) -> TyreFit:
    """Least-squares fit of slipx's tyre to the identified lateral curve of ``axle``
    (``"front"`` or ``"rear"``) over ``0 … FIT_SLIP_RANGE`` rad.

    The identified curves have ``C < 1`` (no peak, a monotone rise to their limit), which
    slipx refuses (C > 1), so the fit keeps C just above 1 where the data ask for it. The
    longitudinal peak ``μ_x0`` is the identified curve's maximum over slip ratios 0 … 1 and
    ``c_kappa`` its slope at zero slip times the static load.
    """
    from scipy.optimize import least_squares

    if axle not in ("front", "rear"):
        raise ConfigError(f"axle must be 'front' or 'rear', got {axle!r}")
    alpha = np.linspace(0.0, FIT_SLIP_RANGE, 201)
    target = identified_mu_y(axle, alpha)

    def residual(p):
        return TyreFit(p[0], p[1], p[2], p[3], 0.0, 0.0).mu_y(alpha) - target

    fit = least_squares(residual, [float(target.max()), 1.2, 0.0, 3.0],
                        bounds=([0.05, 1.001, -10.0, 0.05], [3.0, 2.0, 0.99, 100.0]))
    mu_y0, shape_c, curvature_e, b = (float(v) for v in fit.x)
    kappa = np.linspace(0.0, 1.0, 1001)
    b_x, c_x, d_x = (_NOMINAL[f"{axle}_{k}x"] for k in "BCD")
    return TyreFit(mu_y0, shape_c, curvature_e, b,
                   mu_x0=float(_identified_mu_x(axle, kappa).max()),
                   c_kappa=float(b_x * c_x * d_x * static_tyre_load(axle)))


def plant_mu_y(axle: str, alpha) -> np.ndarray:
    """The plant's pure lateral friction coefficient at the static load (the fitted tyre)."""
    return fit_tyre(axle).mu_y(alpha)


@dataclass(frozen=True, kw_only=True)
class CarConfig:
    """The simulated lab car. Mass, wheelbase, ``l_r`` and ``I_z`` are the identified car's
    (:mod:`hypermpc.models.car`); the rest is chosen, not identified.

    Attributes:
        l_r: centre of gravity → rear axle [m].
        izz: yaw moment of inertia [kg m²].
        h_cog: height of the centre of gravity [m].
        track: track width of both axles [m].
        wheel_radius: loaded tyre radius [m].
        k_mu: load sensitivity, ``μ ∝ (F_z / F_z,static)^(−k_mu)`` [-].
        relax_length: tyre relaxation length [m].
        steer_max: road-wheel angle limit [rad] (the logs reach ±0.55).
        steer_rate_max: servo slew limit [rad/s].
        steer_bandwidth: servo natural frequency [rad/s].
        steer_damping: servo damping ratio [-].
        speed_gain: wheel-speed loop, acceleration demand per m/s of wheel-speed error [1/s].
        speed_integral: its integral gain [1/s²].
        accel_max: acceleration demand limit [m/s²] (the motor's torque limits also apply).
        decel_max: deceleration demand limit [m/s²].
        wheel_torque_max: motor torque limit at the wheels, driving and braking [N m].
        delay_s: actuation delay of both commands [s] (a multiple of ``control_dt``).
        control_dt: command period [s] (the logs' 100 Hz).
        physics_dt: integration step [s] (RK4).
    """

    l_r: float = _NOMINAL["l_r"]
    izz: float = _NOMINAL["I_z"]
    h_cog: float = 0.07
    track: float = 0.28
    wheel_radius: float = 0.05
    k_mu: float = 0.15
    relax_length: float = 0.05
    steer_max: float = 0.55
    steer_rate_max: float = 10.0
    steer_bandwidth: float = 45.0
    steer_damping: float = 0.7
    speed_gain: float = 8.0
    speed_integral: float = 10.0
    accel_max: float = 8.0
    decel_max: float = 8.0
    wheel_torque_max: float = 2.0
    delay_s: float = 0.02
    control_dt: float = 0.01
    physics_dt: float = 0.001

    def __post_init__(self) -> None:
        for name in ("l_r", "izz", "h_cog", "track", "wheel_radius", "relax_length",
                     "steer_max", "steer_rate_max", "steer_bandwidth", "steer_damping",
                     "speed_gain", "accel_max", "decel_max", "wheel_torque_max",
                     "control_dt", "physics_dt"):
            check_positive(f"CarConfig.{name}", getattr(self, name))
        for name in ("k_mu", "speed_integral", "delay_s"):
            check_positive(f"CarConfig.{name}", getattr(self, name), allow_zero=True)
        if not self.l_r < WHEELBASE:
            raise ConfigError(f"CarConfig.l_r must be below the wheelbase {WHEELBASE} m, got "
                              f"{self.l_r}")
        substeps(self.control_dt, self.physics_dt)
        if abs(round(self.delay_s / self.control_dt) * self.control_dt - self.delay_s) > 1e-9:
            raise ConfigError(f"CarConfig.delay_s {self.delay_s} s must be a multiple of "
                              f"control_dt {self.control_dt} s")

    @property
    def delay_steps(self) -> int:
        """The actuation delay in command periods."""
        return round(self.delay_s / self.control_dt)

    def slipx_params(self):
        """slipx's parameter struct for the double-track tier (validated by slipx)."""
        import slipx

        p = slipx.VehicleParams()
        p.mass, p.lr, p.lf, p.izz = MASS, self.l_r, WHEELBASE - self.l_r, self.izz
        p.h_cog, p.track_front, p.track_rear = self.h_cog, self.track, self.track
        p.wheel_radius = self.wheel_radius
        # the identified model's drag is tiny; slipx's resistance is quadratic + rolling
        p.drag_coeff, p.roll_resist = _NOMINAL["Cd2"], 0.0
        p.layout, p.differential = slipx.DriveLayout.AllWheelDrive, slipx.Differential.Open
        front, rear = fit_tyre("front"), fit_tyre("rear")
        # slipx's cornering stiffness is per axle at the static load: 2 · B C μ F_z per tyre
        p.c_alpha_f = 2 * front.b * front.shape_c * front.mu_y0 * static_tyre_load(
            "front", self.l_r)
        p.c_alpha_r = 2 * rear.b * rear.shape_c * rear.mu_y0 * static_tyre_load(
            "rear", self.l_r)
        p.c_kappa = 0.5 * (front.c_kappa + rear.c_kappa)  # one value for all four tyres
        p.tyre_front, p.tyre_rear = self._coefficients(p.tyre_front, front), \
            self._coefficients(p.tyre_rear, rear)
        p.mu_clip = max(front.mu_y0, rear.mu_y0, front.mu_x0, rear.mu_x0)
        p.steer_max, p.steer_rate_max = self.steer_max, self.steer_rate_max
        p.steer_bandwidth, p.steer_damping = self.steer_bandwidth, self.steer_damping
        p.accel_max, p.decel_max, p.v_max = self.accel_max, self.decel_max, 20.0
        # a motor without a useful torque drop-off in the car's speed range, braking as hard
        # as it drives (the car's speed controller brakes with the motor)
        p.torque_stall, p.omega_free = self.wheel_torque_max, 1e4
        p.torque_per_amp, p.current_max = self.wheel_torque_max / 100.0, 100.0
        p.regen_current_max = 100.0
        p.v_eps = 0.2
        problem = p.validate()
        if problem is not None:
            raise ConfigError(f"CarConfig gives slipx parameters it refuses: {problem}")
        return p

    def _coefficients(self, base, fit: TyreFit):
        base.mu_y0, base.mu_x0, base.k_mu = fit.mu_y0, fit.mu_x0, self.k_mu
        base.shape_c, base.curvature_e = fit.shape_c, fit.curvature_e
        base.relax_length = self.relax_length
        return base


@dataclass(frozen=True)
class CarState:
    """What the car's sensors report (the columns of the real logs).

    Attributes:
        x, y: position [m]; yaw: heading [rad];
        v_x, v_y: body-frame velocity [m/s]; r: yaw rate [rad/s];
        omega: mean wheel speed times the tyre radius [m/s]; delta: road-wheel angle [rad].
    """

    x: float
    y: float
    yaw: float
    v_x: float
    v_y: float
    r: float
    omega: float
    delta: float


@dataclass(frozen=True)
class Hidden:
    """What the plant knows and the MPC's model does not (ground truth for reports).

    Attributes:
        fz: normal load per wheel, front left, front right, rear left, rear right [N].
        transfer_long: load moved from the front axle to the rear [N].
        transfer_lat: load moved from the left wheels to the right, both axles [N].
        alpha: slip angle per wheel [rad]; kappa: slip ratio per wheel [-].
        saturated: the tyre's friction ellipse was reached, per wheel.
        ax, ay: body-frame specific force at the centre of gravity [m/s²].
    """

    fz: tuple[float, float, float, float]
    transfer_long: float
    transfer_lat: float
    alpha: tuple[float, float, float, float]
    kappa: tuple[float, float, float, float]
    saturated: tuple[bool, bool, bool, bool]
    ax: float
    ay: float

    @property
    def fz_front(self) -> float:
        """Front-axle normal load [N]."""
        return self.fz[0] + self.fz[1]


@dataclass
class _Loop:
    integral: float = 0.0
    queue: deque = field(default_factory=deque)


class Car:
    """The plant, stepped once per command period.

    ``step(omega_ref, delta_ref)`` queues the commands behind the actuation delay, then runs
    the wheel-speed loop and slipx's double track at ``physics_dt`` for one ``control_dt``.
    """

    def __init__(self, config: CarConfig | None = None):
        import slipx

        self.config = config or CarConfig()
        self._slipx = slipx
        self._model = slipx.VehicleModel.create(slipx.Tier.L2_DoubleTrack,
                                                self.config.slipx_params())
        self._substeps = substeps(self.config.control_dt, self.config.physics_dt)
        self._diag = slipx.StepDiagnostics()
        self.reset()

    def reset(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, v_x: float = 0.0,
              delta: float = 0.0) -> None:
        """Place the car, rolling straight at ``v_x`` with the wheels at ``delta``; the
        delay line holds that speed and angle."""
        s = self._slipx.VehicleState()
        s.pos.x, s.pos.y, s.yaw = x, y, yaw
        s.vel_body.x = v_x
        s.steer = delta
        s.omega_w = [v_x / self.config.wheel_radius] * 4
        self._state = s
        self._loop = _Loop(queue=deque([(v_x, delta)] * self.config.delay_steps))
        self._model.step(self._state, self._slipx.DriveInput(steer_cmd=delta, accel_cmd=0.0),
                         1e-9, self._diag)  # fills the diagnostics at the initial state

    def step(self, omega_ref: float, delta_ref: float) -> None:
        """Advance one command period with the commands ``omega_ref`` (wheel speed times
        radius [m/s]) and ``delta_ref`` (road-wheel angle [rad])."""
        c, loop = self.config, self._loop
        loop.queue.append((float(omega_ref), float(delta_ref)))
        omega_cmd, delta_cmd = loop.queue.popleft()
        for _ in range(self._substeps):
            error = omega_cmd - self.wheel_speed
            demand = c.speed_gain * error + loop.integral
            if -c.decel_max < demand < c.accel_max:  # no wind-up while the demand saturates
                loop.integral += c.speed_integral * error * c.physics_dt
            demand = min(max(demand, -c.decel_max), c.accel_max)
            self._model.step(self._state, self._slipx.DriveInput(
                steer_cmd=delta_cmd, accel_cmd=demand), c.physics_dt, self._diag)

    @property
    def wheel_speed(self) -> float:
        """Mean wheel speed times the tyre radius [m/s]."""
        return 0.25 * sum(self._state.omega_w) * self.config.wheel_radius

    @property
    def state(self) -> CarState:
        """The measured state."""
        s = self._state
        return CarState(s.pos.x, s.pos.y, s.yaw, s.vel_body.x, s.vel_body.y, s.yaw_rate,
                        self.wheel_speed, s.steer)

    @property
    def hidden(self) -> Hidden:
        """The ground truth of the last physics step."""
        d = self._diag
        return Hidden(tuple(d.fz), d.load_transfer_long, d.load_transfer_lat, tuple(d.alpha),
                      tuple(d.kappa), tuple(bool(v) for v in d.tyre_saturated), d.ax, d.ay)
