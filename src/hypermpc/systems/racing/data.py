"""Driving data of the racing plant: a randomised pure-pursuit driver on the lab tracks.

Each episode puts the plant (:class:`~hypermpc.systems.racing.plant.Car`) at a random place
of a random track and drives it for ``episode_s`` seconds at the logs' 100 Hz with a driver
whose style is drawn per episode:

* **line**: the centre line shifted sideways by a smooth random offset (within a fraction of
  the local width), followed by pure pursuit with a speed-proportional look-ahead;
* **speed**: the fastest speed at which the line's curvature ahead keeps the lateral
  acceleration below ``a_lat = f · μ g`` with ``f`` drawn per episode (some episodes above
  1: the car then slides at the grip limit), capped by a drawn top speed;
* **noise**: Ornstein–Uhlenbeck noise on both commands.

An episode that leaves the track (beyond a margin past a boundary) or stops ends there.
The columns are the real logs' (:mod:`hypermpc.systems.f1tenth.data`): states ``v_x, v_y,
r``, controls ``omega_wheels`` (the *measured* wheel speed × radius) and ``delta`` (the
measured road-wheel angle), so the F1TENTH model, windows and predictors apply unchanged.
The extras hold the position, the Frenet coordinates, the driver's commands and what only
the simulator knows (per-wheel loads, load transfer, axle slip angles, accelerations).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hypermpc.data import DatasetSchema, Episode, save_dataset
from hypermpc.errors import ConfigError
from hypermpc.models.car import SINGLE_TRACK, WHEELBASE
from hypermpc.systems._physics import check_positive
from hypermpc.systems.racing.plant import PLANT_GRAVITY, Car, CarConfig, fit_tyre
from hypermpc.systems.racing.track import Track, lab_track_dir, load_track

__all__ = ["DriverConfig", "drive_episode", "generate_racing_data", "racing_schema",
           "TRAINING_TRACKS", "HIDDEN_EXTRAS"]

_log = logging.getLogger(__name__)

TRAINING_TRACKS = ("lab_monza", "lab_usa_v3", "track_bounds_accurate_round_abudhabi")
"""The lab tracks the driving data is collected on (others stay unseen for the race)."""

HIDDEN_EXTRAS = ("fz_fl", "fz_fr", "fz_rl", "fz_rr", "transfer_long", "transfer_lat",
                 "alpha_front", "alpha_rear", "ax", "ay")
"""Ground truth of the simulator, for reports and oracles only (never a network input)."""

_EXTRAS = ("x", "y", "yaw", "s", "n", "mu", "omega_ref", "delta_ref", *HIDDEN_EXTRAS)
_UNITS = {"v_x": "m/s", "v_y": "m/s", "r": "rad/s", "omega": "m/s", "delta": "rad",
          "x": "m", "y": "m", "yaw": "rad", "s": "m", "n": "m", "mu": "rad",
          "omega_ref": "m/s", "delta_ref": "rad", "fz_fl": "N", "fz_fr": "N", "fz_rl": "N",
          "fz_rr": "N", "transfer_long": "N", "transfer_lat": "N", "alpha_front": "rad",
          "alpha_rear": "rad", "ax": "m/s^2", "ay": "m/s^2"}


@dataclass(frozen=True, kw_only=True)
class DriverConfig:
    """The randomised driver (ranges are drawn uniformly per episode).

    Attributes:
        episode_s: length of an episode [s].
        grip_fraction: range of ``f`` in the lateral-acceleration target ``f · μ g`` [-].
        top_speed: range of the top speed [m/s].
        start_speed: speed at the start [m/s].
        offset_fraction: largest sideways offset of the line, as a fraction of the width [-].
        offset_wavelength: range of the offset's wavelength along the track [m].
        lookahead_s: pure pursuit's look-ahead time [s] (at least ``lookahead_min``).
        lookahead_min: shortest look-ahead [m].
        yaw_rate_gain: steering added per rad/s of yaw rate below the pursuit arc's [s].
        preview_s: how far ahead the speed target looks for curvature [s].
        steer_noise: standard deviation [rad] and time constant [s] of the steering noise.
        speed_noise: standard deviation [m/s] and time constant [s] of the speed noise.
        exit_margin: how far past a boundary the car may go before the episode ends [m].
    """

    episode_s: float = 20.0
    grip_fraction: tuple[float, float] = (0.5, 1.25)
    top_speed: tuple[float, float] = (2.5, 5.5)
    start_speed: float = 1.0
    offset_fraction: float = 0.6
    offset_wavelength: tuple[float, float] = (3.0, 10.0)
    lookahead_s: float = 0.3
    lookahead_min: float = 0.3
    yaw_rate_gain: float = 0.2
    preview_s: float = 0.6
    steer_noise: tuple[float, float] = (0.03, 0.15)
    speed_noise: tuple[float, float] = (0.2, 0.5)
    exit_margin: float = 0.3

    def __post_init__(self) -> None:
        for name in ("episode_s", "start_speed", "lookahead_s", "lookahead_min", "preview_s",
                     "exit_margin", "yaw_rate_gain"):
            check_positive(f"DriverConfig.{name}", getattr(self, name))
        for name in ("grip_fraction", "top_speed", "offset_wavelength"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ConfigError(f"DriverConfig.{name} must be a range 0 < low <= high, got "
                                  f"{(low, high)}")


def racing_schema() -> DatasetSchema:
    """The dataset schema of the plant's logs: the real logs' columns and the extras."""
    return DatasetSchema(
        model=SINGLE_TRACK.name, sample_time=0.01,
        states={"v_x": "v_x", "v_y": "v_y", "r": "r"},
        controls={"omega": "omega_wheels", "delta": "delta"},
        extras={name: name for name in _EXTRAS}, units=dict(_UNITS))


def _ou(rng, n, std, tau, dt):
    """An Ornstein–Uhlenbeck path of ``n`` samples with stationary std ``std``."""
    a = math.exp(-dt / tau)
    out = np.empty(n)
    value = rng.normal(0.0, std)
    shock = std * math.sqrt(1 - a * a)
    for k in range(n):
        out[k] = value
        value = a * value + shock * rng.normal()
    return out


def drive_episode(track: Track, rng: np.random.Generator, episode_id: str,
                  driver: DriverConfig | None = None, car: Car | None = None) -> Episode:
    """One episode of the randomised driver on ``track`` (module docstring)."""
    driver = driver or DriverConfig()
    car = car or Car()
    dt = car.config.control_dt
    n_steps = round(driver.episode_s / dt)
    mu = min(fit_tyre("front").mu_y0, fit_tyre("rear").mu_y0)
    a_lat = rng.uniform(*driver.grip_fraction) * mu * PLANT_GRAVITY
    top = rng.uniform(*driver.top_speed)
    wavelength = rng.uniform(*driver.offset_wavelength)
    phase, amplitude = rng.uniform(0, 2 * np.pi), rng.uniform(0, driver.offset_fraction)
    cycles = max(1, round(track.length / wavelength))  # a whole number: the line closes

    def offset(s):
        left, right = track.widths_at(s)
        wave = amplitude * np.sin(2 * np.pi * cycles * np.asarray(s) / track.length + phase)
        return np.where(wave > 0, wave * left, wave * right)

    steer_noise = _ou(rng, n_steps, *driver.steer_noise, dt)
    speed_noise = _ou(rng, n_steps, *driver.speed_noise, dt)
    s0 = rng.uniform(0, track.length)
    x0, y0, yaw0 = track.to_cartesian(s0, offset(s0))
    car.reset(x=float(x0), y=float(y0), yaw=float(yaw0), v_x=driver.start_speed)
    preview = np.linspace(0.0, 1.0, 12)
    rows, extras = [], {name: [] for name in _EXTRAS}
    stopped = 0
    for k in range(n_steps):
        st = car.state
        s, n, mu_rel = (float(v) for v in track.to_frenet(st.x, st.y, st.yaw))
        left, right = track.widths_at(s)
        if n > left + driver.exit_margin or -n > right + driver.exit_margin:
            break
        stopped = stopped + 1 if st.v_x < 0.2 else 0
        if stopped > 50:
            break
        speed = max(st.v_x, 0.5)
        ahead = s + preview * max(speed * driver.preview_s, 0.3)
        kappa = np.abs(track.curvature_at(ahead)).max()
        v_ref = min(top, math.sqrt(a_lat / max(kappa, 1e-3))) + speed_noise[k]
        look = max(driver.lookahead_min, driver.lookahead_s * speed)
        tx, ty, _ = track.to_cartesian(s + look, offset(s + look))
        dx, dy = float(tx) - st.x, float(ty) - st.y
        body_y = -math.sin(st.yaw) * dx + math.cos(st.yaw) * dy
        dist2 = dx * dx + dy * dy
        curvature = 2.0 * body_y / max(dist2, 1e-6)  # pure pursuit's arc to the target
        # plus a yaw-rate correction: the plant understeers, the arc alone runs wide
        delta_ref = (math.atan(WHEELBASE * curvature)
                     + driver.yaw_rate_gain * (curvature * st.v_x - st.r) + steer_noise[k])
        delta_ref = min(max(delta_ref, -car.config.steer_max), car.config.steer_max)
        omega_ref = max(v_ref, 0.3)
        h = car.hidden
        rows.append((st.v_x, st.v_y, st.r, st.omega, st.delta))
        for name, value in (("x", st.x), ("y", st.y), ("yaw", st.yaw), ("s", s), ("n", n),
                            ("mu", mu_rel), ("omega_ref", omega_ref), ("delta_ref", delta_ref),
                            ("fz_fl", h.fz[0]), ("fz_fr", h.fz[1]), ("fz_rl", h.fz[2]),
                            ("fz_rr", h.fz[3]), ("transfer_long", h.transfer_long),
                            ("transfer_lat", h.transfer_lat),
                            ("alpha_front", 0.5 * (h.alpha[0] + h.alpha[1])),
                            ("alpha_rear", 0.5 * (h.alpha[2] + h.alpha[3])), ("ax", h.ax),
                            ("ay", h.ay)):
            extras[name].append(value)
        car.step(omega_ref, delta_ref)
    data = np.asarray(rows, float).reshape(-1, 5)
    yaw = np.unwrap(np.asarray(extras["yaw"], float)) if rows else np.zeros(0)
    extras["yaw"] = yaw
    return Episode(episode_id, np.arange(len(data)) * dt, data[:, :3], data[:, 3:],
                   {name: np.asarray(v, float) for name, v in extras.items()})


def generate_racing_data(out: str | Path, n_episodes: int, seed: int = 0,
                         tracks: tuple[str | Path, ...] = TRAINING_TRACKS,
                         driver: DriverConfig | None = None, car: CarConfig | None = None,
                         min_length: int = 135, episode_s: float | None = None) -> Path:
    """Drive ``n_episodes`` episodes (tracks in turn) and save them as a dataset.

    Episodes shorter than ``min_length`` samples (the car left the track early) are redrawn
    from the same generator; the dataset's ``schema.json`` records what was generated.

    Args:
        out: the dataset folder.
        n_episodes: episodes to keep.
        seed: seed of the episodes' draws.
        tracks: lab track names (``../shared/data/tracks/lab``) or TUM-format files.
        driver: the driver's ranges.
        car: the plant's settings.
        min_length: shortest episode kept [samples] (default: the paper's car windows).
        episode_s: the driver's episode length [s] (overrides ``driver``'s).
    """
    if n_episodes < 1:
        raise ConfigError(f"n_episodes must be >= 1, got {n_episodes}")
    driver = driver or DriverConfig()
    if episode_s is not None:
        driver = dataclasses.replace(driver, episode_s=episode_s)
    min_length = min(min_length, round(driver.episode_s / 0.01))
    loaded = [load_track(track_path(t)) for t in tracks]
    rng = np.random.default_rng(seed)
    plant = Car(car)
    episodes, redrawn, started = [], 0, time.perf_counter()
    while len(episodes) < n_episodes:
        track = loaded[len(episodes) % len(loaded)]
        episode = drive_episode(track, rng, str(len(episodes)), driver, plant)
        if len(episode) < min_length:
            redrawn += 1
            if redrawn > 10 * n_episodes:
                raise ConfigError("the driver leaves the track in almost every episode; "
                                  "lower DriverConfig.grip_fraction or top_speed")
            continue
        episodes.append(episode)
    _log.info("racing data: %d episodes (%d redrawn) in %.1f s", n_episodes, redrawn,
              time.perf_counter() - started)
    return save_dataset(out, episodes, racing_schema())


def track_path(track: str | Path) -> Path:
    """A track file: a path as given, or a lab track by name (``lab_monza``)."""
    path = Path(track)
    if path.suffix == ".csv" or path.exists():
        return path
    folder = lab_track_dir()
    if folder is None:
        raise ConfigError(f"track {track!r}: the lab tracks (../shared/data/tracks/lab) are "
                          "not beside the project; pass a TUM-format file instead")
    path = folder / f"{track}.csv"
    if not path.exists():
        names = sorted(p.stem for p in folder.glob("*.csv"))
        raise ConfigError(f"track {track!r} is neither a file nor a lab track; the lab tracks "
                          f"are {names}, or pass a TUM-format file (x_m, y_m, w_tr_right_m, "
                          f"w_tr_left_m)")
    return path
