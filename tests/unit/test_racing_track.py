"""Race tracks: TUM files read in their three header styles, prepared, and Frenet ↔ Cartesian."""

import numpy as np
import pytest
from conftest import lab_track, write_circle_track

from hypermpc.errors import UserError
from hypermpc.systems.racing.track import TrackError, load_track

LAB_TRACKS = ("lab_curvy_v1", "lab_monza", "lab_usa_v3", "track_bounds_accurate_round_abudhabi",
              "track_bounds_accurate_round_pizza")


@pytest.mark.parametrize("header", ["x_m,y_m,w_tr_right_m,w_tr_left_m",
                                    "# x_m,y_m,w_tr_right_m,w_tr_left_m", None])
def test_a_circle_has_its_length_curvature_and_widths(tmp_path, header):
    track = load_track(write_circle_track(tmp_path / "circle.csv", header=header), smoothing=1e-4)
    assert track.name == "circle"
    assert track.length == pytest.approx(2 * np.pi * 2.0, rel=1e-4)
    np.testing.assert_allclose(track.curvature, 0.5, rtol=2e-3)  # counter-clockwise: left
    np.testing.assert_allclose(track.width_left, 0.3, atol=1e-3)
    np.testing.assert_allclose(np.diff(track.s), track.length / track.s.size)
    reverse = load_track(tmp_path / "circle.csv", reverse=True, smoothing=1e-4)
    np.testing.assert_allclose(reverse.curvature, -0.5, rtol=2e-3)  # clockwise: right


def test_smoothing_narrows_the_track_by_what_it_moves_the_centre_line(tmp_path):
    exact = load_track(write_circle_track(tmp_path / "circle.csv"), smoothing=1e-4)
    smooth = load_track(tmp_path / "circle.csv")  # the default smoothing pulls it inwards
    shrink = (exact.length - smooth.length) / (2 * np.pi)
    assert 0 < shrink < 0.035 * 0.6 * 1.5  # within the allowed RMS distance
    # each width is reduced by the distance between the fitted line and the file's point
    assert np.all(smooth.width_left < 0.3) and np.all(smooth.width_left > 0.3 - 3 * 0.021)


def test_frenet_of_a_circle_is_radius_and_angle(tmp_path):
    track = load_track(write_circle_track(tmp_path / "circle.csv"), smoothing=1e-4)
    angle = np.linspace(0.1, 6.0, 7)
    x, y = 1.8 * np.cos(angle), 1.8 * np.sin(angle)  # 0.2 m inside = to the left
    s, n, mu = track.to_frenet(x, y, angle + np.pi / 2 + 0.05)
    x0, y0, _ = track.centre_at(0.0)
    start = np.arctan2(y0, x0)
    np.testing.assert_allclose(s, 2.0 * ((angle - start) % (2 * np.pi)), atol=1e-3)
    np.testing.assert_allclose(n, 0.2, atol=2e-4)
    np.testing.assert_allclose(mu, 0.05, atol=5e-4)


@pytest.mark.parametrize("name", LAB_TRACKS)
def test_every_lab_track_is_a_closed_smooth_loop_whose_frenet_frame_round_trips(name):
    track = load_track(lab_track(name))
    turning = np.sum(track.curvature) * track.length / track.s.size
    assert abs(abs(turning) - 2 * np.pi) < 0.05  # one full turn: a closed loop
    step = np.abs((np.diff(np.append(track.heading, track.heading[0])) + np.pi)
                  % (2 * np.pi) - np.pi)
    assert step.max() < 0.15  # no kinks at 20 points per metre
    assert track.width_left.min() > 0 and track.width_right.min() > 0
    rng = np.random.default_rng(0)
    s = rng.uniform(0, track.length, 300)
    left, right = track.widths_at(s)
    side = np.where(rng.random(300) < 0.5, 1.0, -1.0)
    # inside a bend the frame is singular at n = 1/κ: stay within half of that
    reach = np.minimum(np.where(side > 0, left, right), 0.5 / np.abs(track.curvature_at(s)))
    n = side * rng.uniform(0, 0.9, 300) * reach
    x, y, yaw = track.to_cartesian(s, n, 0.2)
    s2, n2, mu2 = track.to_frenet(x, y, yaw)
    ds = (s2 - s + track.length / 2) % track.length - track.length / 2
    assert np.abs(ds).max() < 1e-6 and np.abs(n2 - n).max() < 1e-6
    assert np.abs(mu2 - 0.2).max() < 1e-6


def test_the_lab_tracks_that_are_not_circuits_are_refused_by_name():
    with pytest.raises(TrackError, match="closed loop"):
        load_track(lab_track("drift_park_track"))


@pytest.mark.parametrize("text, words", [
    ("a,b,c,d\n1,2,3,4\n", "are not a TUM racetrack file's"),
    ("x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "1,2,0.3,0.3\n" * 3, "at least 8"),
    ("x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "".join(
        f"{np.cos(a)},{np.sin(a)},0.3,{'nan' if i == 4 else 0.3}\n"
        for i, a in enumerate(np.linspace(0, 6, 20))), "data row 5"),
    ("x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "".join(
        f"{np.cos(a)},{np.sin(a)},{-0.1 if i == 2 else 0.3},0.3\n"
        for i, a in enumerate(np.linspace(0, 6, 20))), "width <= 0"),
    ("x_m,y_m,w_tr_right_m,w_tr_left_m\n1,2\n3,4\n", "columns"),
])
def test_a_bad_track_file_is_a_user_error_naming_the_file(tmp_path, text, words):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(TrackError, match=words) as info:
        load_track(path)
    assert isinstance(info.value, UserError) and str(path) in str(info.value)
