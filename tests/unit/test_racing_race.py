"""The race's parts: the Frenet model, the identified lags, lap timing, the plant wrapper."""

import casadi as ca
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import write_circle_track

from hypermpc.models.car import SINGLE_TRACK
from hypermpc.systems.racing import frenet
from hypermpc.systems.racing.plant import CarConfig
from hypermpc.systems.racing.race import Race, RaceConfig, lap_times

LAGS = (0.09, 0.035)


def test_the_frenet_model_is_one_definition_for_jax_and_casadi():
    model = frenet.frenet_model(SINGLE_TRACK, *LAGS)
    assert model.parameter_names[:-1] == SINGLE_TRACK.parameter_names
    assert model.parameter_names[-1] == "kappa"
    x = np.array([3.0, 0.1, 0.05, 2.5, 0.1, 0.8, 2.6, 0.12])
    u = np.array([3.0, 0.2])
    theta = np.append(SINGLE_TRACK.nominal, 0.7)
    from_jax = np.asarray(model.f_jax(jnp.asarray(x), jnp.asarray(u), jnp.asarray(theta)))
    from_casadi = np.asarray(model.casadi_function()(x, u, theta)).ravel()
    np.testing.assert_allclose(from_jax, from_casadi, rtol=1e-5, atol=1e-6)
    # the velocity part is the inner model's, the lags are first order
    inner = np.asarray(SINGLE_TRACK.casadi_function()(x[3:6], x[6:8], theta[:-1])).ravel()
    np.testing.assert_allclose(from_casadi[3:6], inner, rtol=1e-12)
    np.testing.assert_allclose(from_casadi[6:], (u - x[6:]) / np.array(LAGS))


def test_frenet_kinematics_on_a_straight_and_in_a_bend():
    f = frenet.frenet_model(SINGLE_TRACK, *LAGS).casadi_function()
    x = np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 0.0])
    straight = np.asarray(f(x, [2.0, 0.0], np.append(SINGLE_TRACK.nominal, 0.0))).ravel()
    np.testing.assert_allclose(straight[:3], [2.0, 0.0, 0.0], atol=1e-12)
    # left of the centre line in a left bend (κ n > 0) the centre line is shorter ahead
    x[1] = 0.2
    bend = np.asarray(f(x, [2.0, 0.0], np.append(SINGLE_TRACK.nominal, 1.0))).ravel()
    assert bend[0] == pytest.approx(2.0 / (1 - 0.2), rel=1e-3)
    assert bend[2] == pytest.approx(-bend[0])  # driving straight, the road turns away


def test_the_lags_are_fitted_to_the_plants_responses():
    car = CarConfig()
    t_omega, t_delta = frenet.actuator_lags(car)
    # the servo: second order, its first-order equivalent 2ζ/ω_n
    assert t_delta == pytest.approx(2 * car.steer_damping / car.steer_bandwidth, rel=0.25)
    # the wheel-speed loop: slower than the servo, about 1/speed_gain
    assert t_delta < t_omega < 1.5 / car.speed_gain


def test_lap_times_count_full_laps_only():
    dt, length = 0.1, 10.0
    s = 7.0 + 2.0 * np.arange(0, 200) * dt  # 2 m/s from 7 m: the start line at 10, 20, ...
    np.testing.assert_allclose(lap_times(s, dt, length), 5.0, atol=dt + 1e-9)
    assert len(lap_times(s, dt, length)) == 3  # to 46.8 m: crossings at 10 … 40, three laps
    assert lap_times(np.linspace(0, 5, 20), dt, length).size == 0


def test_softplus_does_not_overflow_and_vanishes_inside():
    h = np.array([-10.0, 0.0, 0.2])
    value = frenet.softplus(h, 200.0, np)
    assert np.isfinite(value).all()
    assert value[0] == pytest.approx(2000.0) and value[1] == pytest.approx(np.log(2))
    assert value[2] < 1e-15
    symbolic = ca.Function("sp", [x := ca.SX.sym("h")], [frenet.softplus(x, 200.0)])
    assert float(symbolic(-10.0)) == pytest.approx(2000.0)


@pytest.fixture(scope="module")
def circle_race(tmp_path_factory):
    path = write_circle_track(tmp_path_factory.mktemp("race") / "circle.csv")
    return Race(RaceConfig(tracks=(str(path),), n_episodes=3, episode_s=1.0))


def test_the_plant_reports_the_samples_inside_a_period_and_unwraps_s(circle_race):
    task = circle_race
    plant = task.make_plant()
    obs = plant.reset([0, task.tracks[0].length - 0.05, 2.0])
    assert obs[0] == pytest.approx(task.tracks[0].length - 0.05, abs=1e-3)
    after = plant.step([2.0, 0.0])
    samples = plant.samples()
    assert len(samples) == 2  # 30 ms of 10 ms samples: two inside, the last returned
    s = [obs[0], *(o[0] for o in samples), after[0]]
    assert np.all(np.diff(s) > 0.015)  # over the start line without a jump back
    assert after[0] > task.tracks[0].length


def test_the_stage_parameters_append_the_curvature_along_the_plan(circle_race):
    task = circle_race
    task.begin_episode(task.initial_conditions()[0])
    theta = np.tile(SINGLE_TRACK.nominal, (80, 1))
    x0 = np.array([1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 0.0])
    stage = task.ocp_parameters(theta, x0, None)
    assert stage.shape == (80, SINGLE_TRACK.n_params + 1)
    np.testing.assert_array_equal(stage[:, :-1], theta)
    h = task.settings.intervals
    mid = np.cumsum(h) - 0.5 * h  # first step: the current speed from x0 along the track
    np.testing.assert_allclose(stage[:, -1], task.track.curvature_at(1.0 + 2.0 * mid))
    np.testing.assert_allclose(stage[:, -1], 0.5, rtol=0.06)  # a circle of radius 2
    task.mpc_state(np.array([1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 0.0]), np.array([2.0, 0.0]))
    left, right = task.reference(0)[:, 1], task.reference(0)[:, 2]
    assert np.all((left > 0.1) & (left < 0.3 - task.settings.margin + 1e-9))
    np.testing.assert_allclose(left, right, atol=1e-3)


def test_initial_conditions_go_round_the_tracks_in_turn():
    config = RaceConfig(n_episodes=4, tracks=("lab_monza", "lab_usa_v3"))
    pytest.importorskip("slipx")
    from conftest import lab_track

    lab_track("lab_monza")  # skip without the shared tracks
    task = Race(config)
    initial = task.initial_conditions()
    np.testing.assert_array_equal(initial[:, 0], [0, 1, 0, 1])
    assert np.all(initial[:, 2] == config.start_speed)
    assert np.all((initial[:, 1] >= 0) & (initial[:, 1] < [t.length for t in
                                                            task.tracks][0] + 10))


def test_the_implied_height_is_the_slope_of_l_r_on_the_acceleration():
    from hypermpc.models.car import GRAVITY
    from hypermpc.systems.racing.report import implied_height

    ax = np.random.default_rng(0).normal(0, 3, (50, 20))
    exact = implied_height(0.17 - 0.07 / GRAVITY * ax, ax)
    assert exact["height"] == pytest.approx(0.07) and exact["r2"] == pytest.approx(1.0)
    constant = implied_height(np.full_like(ax, 0.17), ax)
    assert constant["height"] == pytest.approx(0.0, abs=1e-12)
    noisy = implied_height(0.17 - 0.07 / GRAVITY * ax + np.random.default_rng(1).normal(
        0, 0.02, ax.shape), ax)
    assert noisy["height"] == pytest.approx(0.07, rel=0.1) and 0 < noisy["r2"] < 1
