"""The racing plant: slipx's double track as the lab car, with its wheel-speed loop, servo
and delay, checked against the closed-form physics it must obey."""

import numpy as np
import pytest

from hypermpc.errors import ConfigError
from hypermpc.models.car import MASS, WHEELBASE
from hypermpc.systems.racing.plant import (
    FIT_SLIP_RANGE,
    PLANT_GRAVITY,
    Car,
    CarConfig,
    fit_tyre,
    identified_mu_y,
    static_tyre_load,
)

slipx = pytest.importorskip("slipx")


@pytest.fixture(scope="module")
def car():
    return Car()


@pytest.mark.parametrize("axle", ["front", "rear"])
def test_the_plants_lateral_grip_at_the_static_load_is_the_identified_curve(axle):
    config = CarConfig()
    params = config.slipx_params()
    coefficients, c_alpha = ((params.tyre_front, params.c_alpha_f) if axle == "front"
                             else (params.tyre_rear, params.c_alpha_r))
    fz = static_tyre_load(axle)
    tyre = slipx.make_mf_lite(coefficients, 0.5 * c_alpha, fz)  # slipx's own tyre, per tyre
    alpha = np.linspace(0.0, FIT_SLIP_RANGE, 101)
    plant = np.array([-slipx.mf_lite_fy(tyre, a, fz) / fz for a in alpha])
    np.testing.assert_allclose(plant, fit_tyre(axle).mu_y(alpha), atol=1e-12)
    np.testing.assert_allclose(plant, identified_mu_y(axle, alpha), atol=0.01)


def _straight(car, v0, omega_ref, periods):
    car.reset(v_x=v0)
    rows = []
    for _ in range(periods):
        car.step(omega_ref, 0.0)
        h = car.hidden
        rows.append((h.ax, h.transfer_long))
    return np.array(rows[3:])  # after the delay and the first period's transient


def test_a_moderate_straight_line_acceleration_moves_load_as_m_a_h_over_l(car):
    h = car.config.h_cog
    for v0, target in ((1.0, 1.3), (3.0, 2.7)):  # accelerating, braking
        rows = _straight(car, v0, target, 20)
        ax, transfer = rows[:, 0], rows[:, 1]
        assert np.all(np.abs(ax) > 0.3)  # the wheel-speed loop is driving the car
        np.testing.assert_allclose(transfer, MASS * ax * h / WHEELBASE, rtol=1e-3)
        assert np.all(np.sign(transfer) == np.sign(ax))  # accelerating loads the rear


def test_at_the_friction_limit_the_transfer_follows_the_first_force_pass(car):
    """slipx closes the load ↔ force loop in two fixed passes: the transfer comes from the
    acceleration at static loads; at the limit the final acceleration differs from it."""
    h = car.config.h_cog
    for v0, target in ((1.0, 6.0), (4.0, 0.5)):
        rows = _straight(car, v0, target, 25)
        ratio = rows[:, 1] / (MASS * rows[:, 0] * h / WHEELBASE)
        assert np.all(np.abs(ratio - 1) < 0.06)
    # accelerating loads the rear tyres, whose grip is the larger: the final acceleration
    # exceeds the first pass's, so the transfer is below m a h / L (and above when braking)
    accel = _straight(car, 1.0, 6.0, 25)
    brake = _straight(car, 4.0, 0.5, 25)
    assert fit_tyre("rear").mu_x0 > fit_tyre("front").mu_x0
    assert np.all(accel[:, 1] < MASS * accel[:, 0] * h / WHEELBASE)
    assert np.all(brake[:, 1] < MASS * brake[:, 0] * h / WHEELBASE)  # both negative


def test_steady_cornering_saturates_near_mu_g(car):
    mu = max(fit_tyre("front").mu_y0, fit_tyre("rear").mu_y0)
    car.reset(v_x=4.0)
    best, front_saturated = 0.0, False
    for k in range(2000):  # the steering ramps slowly to full lock at a held wheel speed
        car.step(4.0, min(car.config.steer_max, 4e-4 * k))
        best = max(best, abs(car.hidden.ay))
        front_saturated |= any(car.hidden.saturated[:2])
    assert 0.8 * mu * PLANT_GRAVITY < best <= mu * PLANT_GRAVITY
    assert front_saturated  # the front axle lets go first: understeer


def test_lateral_transfer_in_steady_cornering(car):
    c = car.config
    for steer in (0.05, 0.15, 0.3):
        car.reset(v_x=2.5, delta=steer)
        for _ in range(500):
            car.step(2.5, steer)
        hidden = car.hidden
        assert hidden.ay > 0  # a left turn (ISO 8855) ...
        assert hidden.fz[1] > hidden.fz[0] and hidden.fz[3] > hidden.fz[2]  # loads the right
        np.testing.assert_allclose(hidden.transfer_lat, MASS * hidden.ay * c.h_cog / c.track,
                                   rtol=0.02)
        np.testing.assert_allclose(sum(hidden.fz), MASS * PLANT_GRAVITY, rtol=1e-12)


def test_the_servo_answers_a_step_after_the_delay_as_a_second_order_lag(car):
    c = car.config
    car.reset(v_x=2.0)
    angles = []
    for _ in range(40):
        car.step(2.0, 0.1)
        angles.append(car.state.delta)
    angles = np.array(angles)
    assert np.all(angles[: c.delay_steps] == 0.0)  # nothing moves during the delay
    zeta = c.steer_damping
    overshoot = np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    assert angles.max() / 0.1 - 1 == pytest.approx(overshoot, abs=0.01)
    t_peak = np.pi / (c.steer_bandwidth * np.sqrt(1 - zeta**2))  # after the delay
    peak_period = (np.argmax(angles) + 1 - c.delay_steps) * c.control_dt
    assert peak_period == pytest.approx(t_peak, abs=c.control_dt)
    assert angles[-1] == pytest.approx(0.1, abs=1e-3)


def test_the_wheel_speed_loop_holds_the_commanded_speed(car):
    car.reset(v_x=1.0)
    for _ in range(300):
        car.step(3.0, 0.0)
    assert car.state.omega == pytest.approx(3.0, abs=0.01)
    assert car.state.v_x == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("field, value, words", [
    ("h_cog", 0.0, "h_cog"), ("delay_s", 0.015, "multiple of control_dt"),
    ("l_r", 0.4, "below the wheelbase"), ("physics_dt", 0.003, "integer multiple"),
])
def test_a_bad_car_setting_names_the_field(field, value, words):
    with pytest.raises(ConfigError, match=words):
        CarConfig(**{field: value})


def test_the_tyre_fit_figure_is_written(tmp_path):
    from hypermpc.systems.racing.figures import tyre_fit_figure

    path = tyre_fit_figure(tmp_path / "fig" / "tyres.png")
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
