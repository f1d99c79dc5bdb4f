"""The drone's datasets: cascaded-PID flights along random smooth references, in the data format.

Each episode (the paper's appendix C.2, details from the authors' code) tracks random
references of altitude, roll, pitch and yaw
with a cascaded P(D) controller whose gains are drawn per episode; the horizontal position
is not controlled, so the vehicle drifts. Threads each step one ``MjData``; MuJoCo releases
the GIL inside ``mj_step``, so they run in parallel while one of them runs its controller.

Deliberate departures from the reference's ``drone_pid_controler.py`` (for docs/drone.md):

- The thrust feed-forward uses the true total mass (vehicle + payload, 1.825 kg; the
  reference used 0.821 kg) and is tilt-compensated (divided by the body z axis' vertical
  component, at most 1/:data:`MIN_TILT_COSINE`): the references tilt the vehicle by up to
  ≈ 0.7 rad, where an uncompensated P loop would sag by ~20 % of the weight.
- The mixer inverts the true moment map (:data:`~hypermpc.systems.drone.sim.ALLOCATION`:
  arms 0.18 and 0.14 m, yaw coefficient c) instead of the reference's arm of 0.1 m, so the
  moment commands are moments (the rate loop's sign is then +, not the reference's −). When
  a motor would leave [0, 13] N, the yaw moment is scaled down first (thrust and roll/pitch
  keep priority), then the thrusts are clipped.
- The yaw error is wrapped to [−π, π].
- The D terms are derivatives (error difference / sample time) with ``kd`` = 1e-4 s, which
  is the reference's 0.01 per raw per-sample difference at 100 Hz (they are small: the
  loops are essentially P controllers, as in the reference).
- Episodes start hovering at rest at 2 m with the payload hanging (the reference started on
  the floor with the rope stretched by 0.2 m), then the 1 s warm-up holds 2 m, level.
- An episode whose altitude leaves :data:`ALTITUDE_RANGE` is redrawn (references and gains)
  from the same generator; ``generate_episodes`` returns how often (it is rare).
"""

from __future__ import annotations

import concurrent.futures
import logging
import math
import os
import time
from pathlib import Path

import mujoco
import numpy as np

from hypermpc import bspline
from hypermpc.data import DatasetSchema, Episode, save_dataset
from hypermpc.errors import ConfigError
from hypermpc.systems.drone.sim import (
    ALLOCATION,
    GRAVITY,
    MAX_THRUST,
    PAYLOAD_MASS,
    STATE_NAMES,
    DroneSimulator,
    Rope,
)

__all__ = ["generate_episodes", "generate_drone_data", "ALTITUDE_RANGE", "ATTITUDE_KP_RANGE",
           "ALTITUDE_KP_RANGE", "VERTICAL_VELOCITY_KP_RANGE", "RATE_KP", "DERIVATIVE_GAIN",
           "MIN_TILT_COSINE", "WARMUP_S", "INITIAL_ALTITUDE", "N_CONTROL_POINTS"]

_log = logging.getLogger(__name__)

N_CONTROL_POINTS = 25
"""Control points of each reference spline, ~ U(-1, 1) with the first and last 0 (authors' code)."""

WARMUP_S = 1.0
"""Samples with ``t <= WARMUP_S`` track 2 m altitude and a level attitude (the authors' warm-up)."""

INITIAL_ALTITUDE = 2.0
"""Altitude of the hover an episode starts from, and of the warm-up reference, m."""

ATTITUDE_KP_RANGE = (1.5, 6.0)
"""Attitude loop: desired body rate per rad of error, 1/s, drawn per episode (authors' range)."""

ALTITUDE_KP_RANGE = (3.0, 15.0)
"""Altitude loop: desired vertical velocity per m of error, 1/s, drawn per episode."""

VERTICAL_VELOCITY_KP_RANGE = (3.0, 15.0)
"""Vertical-velocity loop: acceleration command per m/s of error, 1/s, drawn per episode."""

RATE_KP = 0.7
"""Body-rate loop: moment per rad/s of error, N m s/rad (authors' gain)."""

DERIVATIVE_GAIN = 1e-4
"""``kd`` of the attitude, altitude and vertical-velocity loops, s (module notes)."""

MAX_RATE, MAX_CLIMB = 5.0, 10.0  # the authors' limits: desired body rates (rad/s), climb (m/s)

MIN_TILT_COSINE = 0.5
"""The tilt compensation divides the collective thrust by at most 1 / 0.5."""

ALTITUDE_RANGE = (0.5, 10.0)
"""An episode whose vehicle leaves this altitude range (m) is redrawn."""

_MAX_ROUNDS = 20
_EXTRA_NAMES = ("payload_x", "payload_y", "payload_z", "payload_vx", "payload_vy",
                "payload_vz", "rope_fx", "rope_fy", "rope_fz")

# The mixer: u_i = T/4 + s_x,i Mx/(4·0.18) + s_y,i My/(4·0.14) + s_z,i Mz/(4c), the inverse
# of ALLOCATION (its rows are orthogonal), written out for the per-sample Python loop.
_INVERSE = [tuple(float(v) for v in row) for row in np.linalg.inv(ALLOCATION)]


def _fly(sim: DroneSimulator, references: list, gains: tuple[float, float, float],
         states: np.ndarray, thrusts: np.ndarray, hidden: np.ndarray) -> bool:
    """One episode into the given ``[T, ...]`` rows; False once the altitude leaves range."""
    kp_att, kp_z, kp_vz = gains
    mass = float(sim.model.body_mass.sum())  # vehicle + payload (+ beads): the feed-forward
    kd = DERIVATIVE_GAIN / sim.sample_time
    z_low, z_high = ALTITUDE_RANGE
    (a1, r1, p1, y1), (a2, r2, p2, y2), (a3, r3, p3, y3), (a4, r4, p4, y4) = _INVERSE
    d, ctrl, two_pi = sim.data, sim.data.ctrl, 2.0 * math.pi
    qpos, qvel = d.qpos, d.qvel
    vehicle_q, vehicle_v = slice(sim._qpos, sim._qpos + 7), slice(sim._dof, sim._dof + 6)
    first = True
    n_samples = len(references)
    for i, (z_ref, roll_ref, pitch_ref, yaw_ref) in enumerate(references):
        state = qpos[vehicle_q].tolist() + qvel[vehicle_v].tolist()
        states[i] = state
        sim.read_hidden(hidden[i])
        _, _, z, qw, qx, qy, qz, _, _, vz, bx, by, bz = state
        if not z_low <= z <= z_high:
            return False
        # ZYX Euler angles of the body→world quaternion (as the authors' PID)
        tilt = 1.0 - 2.0 * (qx * qx + qy * qy)  # vertical component of the body z axis
        roll = math.atan2(2.0 * (qw * qx + qy * qz), tilt)
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (qw * qy - qz * qx))))
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        e_roll, e_pitch = roll_ref - roll, pitch_ref - pitch
        e_yaw, e_z = math.remainder(yaw_ref - yaw, two_pi), z_ref - z
        if first:  # no derivative kick on the first sample
            prev_roll, prev_pitch, prev_yaw, prev_z = e_roll, e_pitch, e_yaw, e_z
        vz_ref = max(-MAX_CLIMB, min(MAX_CLIMB, kp_z * e_z + kd * (e_z - prev_z)))
        e_vz = vz_ref - vz
        if first:
            prev_vz, first = e_vz, False
        wx = max(-MAX_RATE, min(MAX_RATE, kp_att * e_roll + kd * (e_roll - prev_roll)))
        wy = max(-MAX_RATE, min(MAX_RATE, kp_att * e_pitch + kd * (e_pitch - prev_pitch)))
        wz = max(-MAX_RATE, min(MAX_RATE, kp_att * e_yaw
                                + kd * math.remainder(e_yaw - prev_yaw, two_pi)))
        accel = kp_vz * e_vz + kd * (e_vz - prev_vz)
        prev_roll, prev_pitch, prev_yaw, prev_z, prev_vz = e_roll, e_pitch, e_yaw, e_z, e_vz
        mx, my, mz = RATE_KP * (wx - bx), RATE_KP * (wy - by), RATE_KP * (wz - bz)
        total = mass * (GRAVITY + accel) / max(tilt, MIN_TILT_COSINE)
        total = max(0.0, min(4.0 * MAX_THRUST, total))
        base = (a1 * total + r1 * mx + p1 * my, a2 * total + r2 * mx + p2 * my,
                a3 * total + r3 * mx + p3 * my, a4 * total + r4 * mx + p4 * my)
        yaw_part = (y1 * mz, y2 * mz, y3 * mz, y4 * mz)
        scale = 1.0  # the largest share of the yaw moment that keeps every motor in range
        for b, y in zip(base, yaw_part):  # noqa: B905 (both have 4 entries)
            if y > 0.0 and b + y > MAX_THRUST:
                scale = min(scale, max(0.0, (MAX_THRUST - b) / y))
            elif y < 0.0 and b + y < 0.0:
                scale = min(scale, max(0.0, -b / y))
        u = [max(0.0, min(MAX_THRUST, b + scale * y))
             for b, y in zip(base, yaw_part)]  # noqa: B905
        thrusts[i] = u
        if i + 1 < n_samples:  # row i's thrusts act during [t_i, t_{i+1}) (authors' data)
            ctrl[sim._ctrl] = u
            sim.advance()
    return True


def _fly_episodes(episodes: np.ndarray, references: np.ndarray, gains: np.ndarray,
                  out: dict[str, np.ndarray], simulator: dict) -> np.ndarray:
    # One simulator (own MjModel and MjData) per worker thread; rows of ``out`` written by
    # different threads never overlap. reset() calls mj_resetData, which clears the solver's
    # warm start, so an episode does not depend on the thread that ran it.
    sim = DroneSimulator(**simulator)
    # No geom can reach the floor while the CoM stays above ALTITUDE_RANGE[0] = 0.5 m (the
    # vehicle's farthest point is 0.36 m from its CoM, the payload does not collide), and an
    # episode that goes lower is redrawn: collision detection would only cost time.
    sim.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    ok = np.zeros(len(episodes), dtype=bool)
    start = np.array([0.0, 0.0, INITIAL_ALTITUDE, 1.0] + [0.0] * 9)
    for k, e in enumerate(episodes):
        sim.reset(start)
        ok[k] = _fly(sim, references[e].tolist(), tuple(gains[e]), out["states"][e],
                     out["thrusts"][e], out["hidden"][e])
    return ok


def _draw(rng: np.random.Generator, n: int, n_samples: int, sample_time: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """``[n, T, 4]`` references (z m, roll, pitch, yaw rad) and ``[n, 3]`` gains."""
    points = rng.uniform(-1.0, 1.0, size=(n, 4, N_CONTROL_POINTS))
    points[:, :, [0, -1]] = 0.0
    gains = np.stack([rng.uniform(*ATTITUDE_KP_RANGE, size=n),
                      rng.uniform(*ALTITUDE_KP_RANGE, size=n),
                      rng.uniform(*VERTICAL_VELOCITY_KP_RANGE, size=n)], axis=1)
    s = bspline.evaluate(points.reshape(n * 4, -1).T, np.linspace(0.0, 1.0, n_samples))
    s = s.T.reshape(n, 4, n_samples).transpose(0, 2, 1)
    references = s * np.array([2.0, 0.5, 0.5, math.pi]) + np.array([4.5, 0.0, 0.0, 0.0])
    warmup = np.arange(n_samples) * sample_time <= WARMUP_S + 1e-9 * sample_time
    references[:, warmup] = (INITIAL_ALTITUDE, 0.0, 0.0, 0.0)
    return references, gains


def generate_episodes(n_episodes: int, seed: int, *, rope_length: float = 1.0,
                      rope: str | Rope = "tendon", episode_s: float = 20.0,
                      sample_time: float = 0.01, timestep: float = 1e-3,
                      n_threads: int | None = None, payload_mass: float = PAYLOAD_MASS
                      ) -> dict[str, np.ndarray]:
    """Fly episodes along random references with the cascaded PID (the paper's appendix C.2).

    Per episode: 25 control points ~ U(-1, 1) (first and last 0) for each of altitude, roll,
    pitch and yaw, a degree-4 clamped B-spline ``s`` over the episode, ``z_ref = 2 s + 4.5``
    m, ``roll_ref = pitch_ref = 0.5 s``, ``yaw_ref = π s`` rad, replaced by 2 m and a level
    attitude for ``t <= 1 s``; gains ``kp_att ~ U(1.5, 6)``, ``kp_z ~ U(3, 15)``,
    ``kp_vz ~ U(3, 15)``. Every episode starts hovering at rest at (0, 0, 2) m, payload
    hanging. All random numbers come from ``np.random.default_rng(seed)``, drawn up front
    (control points ``[E, 4, 25]``, then the three gains ``[E]`` each); an episode whose
    altitude leaves [0.5, 10] m is redrawn from the same generator after all episodes have
    flown (in episode order, again until none leaves), so the result does not depend on
    ``n_threads``.

    Args:
        n_episodes: number of episodes ``E`` (>= 1).
        seed: seed of the random generator.
        rope_length: ``L``, m.
        rope: ``"tendon"`` (the paper's), ``"chain"`` or a
            :class:`~hypermpc.systems.drone.sim.Rope`.
        episode_s: episode duration, s; ``T = round(episode_s / sample_time)`` samples.
        sample_time: sample period, s.
        timestep: physics step, s.
        n_threads: worker threads; default ``os.cpu_count()``.
        payload_mass: kg.

    Returns:
        ``t [T]`` (s), ``states [E, T, 13]`` (``STATE_NAMES``), ``thrusts [E, T, 4]`` (N,
        row ``i`` acts during ``[t_i, t_{i+1})``), ``payload_position``, ``payload_velocity``,
        ``rope_force`` (world force on the vehicle) ``[E, T, 3]``, ``rope_tension [E, T]``,
        ``references [E, T, 4]`` (z, roll, pitch, yaw), ``gains [E, 3]`` (kp_att, kp_z,
        kp_vz) and ``redraws [E]`` (how often each episode was redrawn).

    Raises:
        ConfigError: for a bad argument. RuntimeError: if episodes keep leaving the range.
    """
    if isinstance(n_episodes, bool) or int(n_episodes) != n_episodes or n_episodes < 1:
        raise ConfigError(f"n_episodes must be an integer >= 1, got {n_episodes!r}")
    if not (isinstance(episode_s, int | float) and math.isfinite(episode_s) and episode_s > 0):
        raise ConfigError(f"episode_s must be a finite number > 0 s, got {episode_s!r}")
    n_threads = (os.cpu_count() or 1) if n_threads is None else n_threads
    if isinstance(n_threads, bool) or int(n_threads) != n_threads or n_threads < 1:
        raise ConfigError(f"n_threads must be an integer >= 1, got {n_threads!r}")
    simulator = dict(rope_length=rope_length, rope=rope, timestep=timestep,
                     sample_time=sample_time, payload_mass=payload_mass)
    check = DroneSimulator(**simulator)  # validates the rest before any thread starts
    hover = GRAVITY * float(check.model.body_mass.sum()) / 4
    if hover > 0.75 * MAX_THRUST:
        raise ConfigError(f"payload_mass {payload_mass!r} kg is too heavy: hovering takes "
                          f"{hover:.1f} N per motor, more than 75 % of the {MAX_THRUST} N a motor "
                          "gives, and the controller needs the rest to steer")
    n_samples = round(episode_s / sample_time)
    if n_samples < 2:
        raise ConfigError(f"episode_s {episode_s!r} s must span at least 2 samples of "
                          f"{sample_time!r} s")
    n_episodes = int(n_episodes)

    rng = np.random.default_rng(seed)
    references, gains = _draw(rng, n_episodes, n_samples, sample_time)
    out = {"states": np.zeros((n_episodes, n_samples, 13)),
           "thrusts": np.zeros((n_episodes, n_samples, 4)),
           "hidden": np.zeros((n_episodes, n_samples, 9))}
    redraws = np.zeros(n_episodes, dtype=np.int64)
    pending = np.arange(n_episodes)
    for _ in range(_MAX_ROUNDS):
        workers = min(int(n_threads), len(pending))
        if workers == 1:
            ok = _fly_episodes(pending, references, gains, out, simulator)
        else:
            with concurrent.futures.ThreadPoolExecutor(workers) as pool:
                futures = [pool.submit(_fly_episodes, pending[w::workers], references, gains,
                                       out, simulator) for w in range(workers)]
                ok = np.empty(len(pending), dtype=bool)
                for w, future in enumerate(futures):
                    ok[w::workers] = future.result()  # re-raises a worker's error here
        pending = pending[~ok]
        if not pending.size:
            break
        redraws[pending] += 1
        references[pending], gains[pending] = _draw(rng, len(pending), n_samples, sample_time)
    else:
        raise RuntimeError(f"episodes {pending.tolist()} left the altitude range "
                           f"{ALTITUDE_RANGE} m in {_MAX_ROUNDS} draws each; the controller "
                           "or the rope settings do not suit this vehicle")
    hidden = out["hidden"]
    return {"t": np.arange(n_samples) * sample_time, "states": out["states"],
            "thrusts": out["thrusts"], "payload_position": hidden[..., 0:3],
            "payload_velocity": hidden[..., 3:6], "rope_force": hidden[..., 6:9],
            "rope_tension": np.linalg.norm(hidden[..., 6:9], axis=-1),
            "references": references, "gains": gains, "redraws": redraws}


def generate_drone_data(out_dir: str | Path, n_episodes: int = 300, seed: int = 0, *,
                        rope_length: float = 1.0, rope: str | Rope = "tendon",
                        episode_s: float = 20.0, n_threads: int | None = None,
                        payload_mass: float = PAYLOAD_MASS) -> Path:
    """Fly episodes with the MuJoCo quadrotor and save them in the user-data format.

    Model ``"quadrotor"``: states ``x … bz`` (:data:`~hypermpc.systems.drone.sim.
    STATE_NAMES`), controls ``t1 … t4`` (N; the reference's planned-control channel, which
    duplicated ``t1``, is not copied), extras ``payload_x/y/z``, ``payload_vx/vy/vz``,
    ``rope_fx/fy/fz``, ``rope_tension`` and ``ref_z``, ``ref_roll``, ``ref_pitch``,
    ``ref_yaw``. Logs the speed (simulated s per wall s) and the redraws at INFO.

    Args:
        out_dir: target folder (``episodes.parquet`` + ``schema.json``).
        n_episodes: number of episodes (paper: 300 per rope length).
        seed, rope_length, rope, episode_s, n_threads, payload_mass: as in
            :func:`generate_episodes` (0.01 s samples, 1e-3 s physics).

    Returns:
        The folder.
    """
    start = time.perf_counter()
    data = generate_episodes(n_episodes, seed, rope_length=rope_length, rope=rope,
                             episode_s=episode_s, n_threads=n_threads, payload_mass=payload_mass)
    wall = time.perf_counter() - start
    simulated = n_episodes * (data["t"].size - 1) * float(data["t"][1])
    _log.info("flew %d drone episodes (%.0f simulated s) in %.1f s: %.1f simulated s per wall "
              "s; %d episodes redrawn", n_episodes, simulated, wall, simulated / wall,
              int(np.count_nonzero(data["redraws"])))
    extras_of = [("payload_position", 3), ("payload_velocity", 3), ("rope_force", 3)]
    episodes = []
    for k in range(n_episodes):
        columns = np.concatenate([data[key][k] for key, _ in extras_of], axis=1)
        extras = dict(zip(_EXTRA_NAMES, columns.T, strict=True))
        extras["rope_tension"] = data["rope_tension"][k]
        extras.update(zip(("ref_z", "ref_roll", "ref_pitch", "ref_yaw"),
                          data["references"][k].T, strict=True))
        episodes.append(Episode(id=f"episode_{k}", t=data["t"], states=data["states"][k],
                                controls=data["thrusts"][k], extras=extras))
    units = dict.fromkeys(("x", "y", "z", "payload_x", "payload_y", "payload_z", "ref_z"), "m")
    units.update(dict.fromkeys(("qw", "qx", "qy", "qz"), "-"))
    units.update(dict.fromkeys(("vx", "vy", "vz", "payload_vx", "payload_vy", "payload_vz"),
                               "m/s"))
    units.update(dict.fromkeys(("bx", "by", "bz"), "rad/s"))
    units.update(dict.fromkeys(("t1", "t2", "t3", "t4", "rope_fx", "rope_fy", "rope_fz",
                                "rope_tension"), "N"))
    units.update(dict.fromkeys(("ref_roll", "ref_pitch", "ref_yaw"), "rad"))
    names = list(_EXTRA_NAMES) + ["rope_tension", "ref_z", "ref_roll", "ref_pitch", "ref_yaw"]
    schema = DatasetSchema(
        model="quadrotor", sample_time=float(data["t"][1]),
        states={n: n for n in STATE_NAMES}, controls={f"t{i}": f"t{i}" for i in range(1, 5)},
        extras={n: n for n in names}, units=units)
    return save_dataset(out_dir, episodes, schema)
