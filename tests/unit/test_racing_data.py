"""Driving data of the racing plant: the real logs' columns, the simulator's truth as extras."""

import numpy as np
import pytest
from conftest import lab_track, write_circle_track

from hypermpc.data import load_dataset, make_windows
from hypermpc.errors import ConfigError
from hypermpc.models.car import MASS, SINGLE_TRACK
from hypermpc.systems.racing.data import (
    HIDDEN_EXTRAS,
    DriverConfig,
    drive_episode,
    generate_racing_data,
)
from hypermpc.systems.racing.plant import PLANT_GRAVITY, Car
from hypermpc.systems.racing.track import load_track


def test_a_driven_episode_stays_on_the_track_and_logs_what_the_car_measured(tmp_path):
    track = load_track(write_circle_track(tmp_path / "ring.csv", radius=3.0, width=0.5))
    car = Car()
    episode = drive_episode(track, np.random.default_rng(0), "0",
                            DriverConfig(episode_s=4.0, grip_fraction=(0.6, 0.6)), car)
    assert len(episode) == 400  # a gentle driver on a wide ring: no exit
    e = episode.extras
    assert np.all(np.abs(e["n"]) < 0.5)
    v_x, omega = episode.states[:, 0], episode.controls[:, 0]
    assert v_x[-1] > 1.5  # it accelerated from the start speed
    np.testing.assert_allclose(omega[100:], v_x[100:], rtol=0.1)  # measured wheel speed
    np.testing.assert_allclose(e["fz_fl"] + e["fz_fr"] + e["fz_rl"] + e["fz_rr"],
                               MASS * PLANT_GRAVITY, rtol=1e-9)
    assert np.mean(e["ay"][100:]) > 0.5  # a counter-clockwise ring: turning left
    assert np.all(np.diff(e["yaw"]) < 0.1)  # unwrapped


def test_generated_data_loads_for_the_single_track_model_and_windows_like_the_logs(tmp_path):
    folder = generate_racing_data(tmp_path / "data", 3, seed=1, tracks=(lab_track("lab_usa_v3"),),
                                  driver=DriverConfig(episode_s=2.0))
    dataset = load_dataset(folder, SINGLE_TRACK)
    assert [ep.id for ep in dataset.episodes] == ["0", "1", "2"]
    assert dataset.schema.controls == {"omega": "omega_wheels", "delta": "delta"}
    assert set(HIDDEN_EXTRAS) <= set(dataset.episodes[0].extras)
    windows = make_windows(dataset, 50, 85, stride=5)
    assert len(windows) > 0


def test_an_episode_that_leaves_the_track_ends_there(tmp_path):
    track = load_track(write_circle_track(tmp_path / "tight.csv", radius=1.0, width=0.15))
    fast = DriverConfig(episode_s=5.0, grip_fraction=(3.0, 3.0), top_speed=(6.0, 6.0),
                        start_speed=3.0, exit_margin=0.1)
    episode = drive_episode(track, np.random.default_rng(0), "0", fast)
    assert 0 < len(episode) < 500
    assert np.abs(episode.extras["n"]).max() < 0.15 + 0.1 + 0.05


@pytest.mark.parametrize("kwargs, words", [
    ({"grip_fraction": (1.0, 0.5)}, "grip_fraction"), ({"episode_s": 0.0}, "episode_s")])
def test_a_bad_driver_setting_names_the_field(kwargs, words):
    with pytest.raises(ConfigError, match=words):
        DriverConfig(**kwargs)


def test_the_true_l_r_puts_the_models_front_load_on_the_plants(tmp_path):
    from hypermpc.models.car import GRAVITY, SINGLE_TRACK, WHEELBASE
    from hypermpc.systems.racing.report import true_l_r

    track = load_track(write_circle_track(tmp_path / "ring.csv", radius=3.0, width=0.5))
    car = Car()
    episode = drive_episode(track, np.random.default_rng(0), "0",
                            DriverConfig(episode_s=4.0, grip_fraction=(0.6, 0.6)), car)
    windows = make_windows([episode], 10, 20, stride=5)
    truth = true_l_r(windows, 0.01)
    l_r = truth[..., SINGLE_TRACK.parameter_index("l_r")]
    front = windows.extras["fz_fl"] + windows.extras["fz_fr"]
    np.testing.assert_allclose(MASS * GRAVITY * l_r / WHEELBASE, front, rtol=1e-12)
    assert np.isnan(np.delete(truth, SINGLE_TRACK.parameter_index("l_r"), axis=-1)).all()
    # accelerating from the start speed moves load to the rear: l_r below the static one
    static = car.config.l_r * PLANT_GRAVITY / GRAVITY
    assert l_r[0, 0] < static and abs(np.median(l_r) - static) < 0.05 * static
