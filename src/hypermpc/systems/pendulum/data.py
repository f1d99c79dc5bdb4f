"""The pendulum's datasets: MuJoCo episodes under random torques, in the user-data format.

Data generation steps one MuJoCo ``MjData`` per thread with ``mj_step(m, d, nstep=k)`` once
per sample; MuJoCo releases the GIL while stepping, so the threads run in parallel.
"""

from __future__ import annotations

import concurrent.futures
import math
import os
from pathlib import Path

import numpy as np

from hypermpc import bspline
from hypermpc.data import DatasetSchema, Episode, save_dataset
from hypermpc.errors import ConfigError
from hypermpc.systems.pendulum.sim import (
    DQ0_MAX,
    PendulumSimulator,
    _check_positive,
    _substeps,
    build_pendulum_xml,
)

__all__ = ["generate_pendulum_data", "generate_episodes"]


def _simulate_episodes(episodes: np.ndarray, tau: np.ndarray, q0: np.ndarray,
                       dq0: np.ndarray, out: dict[str, np.ndarray], backlash_deg: float | None,
                       timestep: float, sample_time: float, physics: dict) -> None:
    # One simulator (own MjModel and MjData) per worker thread; rows of ``out`` written by
    # different threads never overlap. mj_resetData in reset() clears the solver warm start,
    # so an episode does not depend on which thread ran it or on what ran before.
    sim = PendulumSimulator(backlash_deg, timestep, sample_time, **physics)
    n_samples = tau.shape[1]
    for e in episodes:
        obs = sim.reset(float(q0[e]), float(dq0[e]))
        for i in range(n_samples):
            out["q"][e, i], out["dq"][e, i] = obs
            out["backlash"][e, i] = sim.backlash_angle
            out["dbacklash"][e, i] = sim.backlash_velocity
            out["contact"][e, i] = sim.in_contact
            if i + 1 < n_samples:  # row i's control acts during [t_i, t_{i+1}) (authors' data)
                obs = sim.step(float(tau[e, i]))


def _bang_bang_torques(rng: np.random.Generator, n_episodes: int, n_samples: int,
                       sample_time: float, u_max: float) -> np.ndarray:
    """``[B, T]`` piecewise-constant torques: segments of U(0.03, 1) s at ±u_max (p = 0.8)
    or at a level U(-u_max, u_max)."""
    tau = np.empty((n_episodes, n_samples))
    for e in range(n_episodes):
        start = 0
        while start < n_samples:
            length = max(1, round(rng.uniform(0.03, 1.0) / sample_time))
            saturated = rng.random() < 0.8
            level = rng.choice([-u_max, u_max]) if saturated else rng.uniform(-u_max, u_max)
            tau[e, start:start + length] = level
            start += length
    return tau


def generate_episodes(n_episodes: int, seed: int, backlash_deg: float | None = 15.0,
                      episode_s: float = 10.0, sample_time: float = 0.01,
                      timestep: float = 1e-4, n_control_points: int = 15, u_max: float = 1.0,
                      n_threads: int | None = None, bang_bang_episodes: int = 0,
                      **physics: float) -> dict[str, np.ndarray]:
    """Simulate episodes under random B-spline torques (the paper's appendix B.2).

    Per episode: ``n_control_points`` control points ~ U(-u_max, u_max) with the first and
    last set to 0, evaluated as a degree-4 clamped B-spline at ``T`` uniform points, times 2,
    clipped to ``[-u_max, u_max]`` (the paper's "control points ~ U[-2, 2], clipped to
    [-1, 1]"); initial motor state ``q0 ~ U(-π, π)``, ``dq0 ~ U(-10, 10)``, gears centred.
    All random numbers are drawn up front from ``np.random.default_rng(seed)`` (control
    points ``[E, n]``, then ``q0 [E]``, then ``dq0 [E]``), so the result does not depend on
    ``n_threads``.

    ``bang_bang_episodes`` ``B`` more episodes follow (not in the paper): piecewise-constant
    torques like a swing-up MPC's saturated plans — segments of U(0.03, 1) s, each at ±u_max
    (probability 0.8) or U(-u_max, u_max) — with initial states drawn as above. Their random
    numbers are drawn after all of the spline episodes', so the first ``E`` episodes are the
    same with and without them.

    Args:
        n_episodes: number of episodes ``E`` (>= 1).
        seed: seed of the random generator.
        backlash_deg: free play on each side, degrees; ``None`` for no backlash.
        episode_s: episode duration, s; ``T = round(episode_s / sample_time)`` samples.
        sample_time: sample period, s.
        timestep: physics step, s.
        n_control_points: control points of the torque spline.
        u_max: torque limit, N m.
        n_threads: worker threads; default ``os.cpu_count()``.
        bang_bang_episodes: episodes ``B`` with bang-bang torques after the spline ones.
        **physics: further keyword arguments of :func:`build_pendulum_xml`.

    Returns:
        ``t [T]`` = ``arange(T) * sample_time`` (s), and float64 ``[E + B, T]`` arrays ``q``
        (rad, unwrapped absolute link angle, 0 down), ``dq`` (rad/s), ``tau`` (N m, applied
        during ``[t_i, t_{i+1})``), ``backlash`` (rad), ``dbacklash`` (rad/s) and
        ``contact`` (1.0 when the gears touch). Row ``i`` is the state at ``t_i``.
    """
    if int(n_episodes) != n_episodes or n_episodes < 1:
        raise ConfigError(f"n_episodes must be an integer >= 1, got {n_episodes!r}")
    _check_positive("episode_s", episode_s)
    _check_positive("u_max", u_max)
    if int(bang_bang_episodes) != bang_bang_episodes or bang_bang_episodes < 0:
        raise ConfigError(f"bang_bang_episodes must be an integer >= 0, got "
                          f"{bang_bang_episodes!r}")
    if int(n_control_points) != n_control_points or n_control_points < 2:
        raise ConfigError(f"n_control_points must be an integer >= 2, got {n_control_points!r}")
    n_samples = round(episode_s / sample_time)
    if n_samples < 2:
        raise ConfigError(f"episode_s {episode_s!r} s must span at least 2 samples of "
                          f"{sample_time!r} s")
    _substeps(sample_time, timestep)
    build_pendulum_xml(backlash_deg, timestep, **physics)  # validate before the threads
    n_threads = (os.cpu_count() or 1) if n_threads is None else n_threads
    if int(n_threads) != n_threads or n_threads < 1:
        raise ConfigError(f"n_threads must be an integer >= 1, got {n_threads!r}")
    n_spline = int(n_episodes)
    n_episodes = n_spline + int(bang_bang_episodes)
    _check_memory(n_episodes, n_samples)
    n_threads = min(int(n_threads), n_episodes)

    rng = np.random.default_rng(seed)
    control_points = rng.uniform(-u_max, u_max, size=(n_spline, int(n_control_points)))
    control_points[:, 0] = control_points[:, -1] = 0.0  # the torque starts and ends at 0
    q0 = rng.uniform(-math.pi, math.pi, size=n_spline)
    dq0 = rng.uniform(-DQ0_MAX, DQ0_MAX, size=n_spline)
    spline = bspline.evaluate(control_points.T, np.linspace(0.0, 1.0, n_samples))  # [T, E]
    tau = np.clip(2.0 * spline.T, -u_max, u_max)
    if bang_bang_episodes:
        bang = _bang_bang_torques(rng, int(bang_bang_episodes), n_samples, sample_time, u_max)
        tau = np.vstack([tau, bang])
        q0 = np.concatenate([q0, rng.uniform(-math.pi, math.pi, size=len(bang))])
        dq0 = np.concatenate([dq0, rng.uniform(-DQ0_MAX, DQ0_MAX, size=len(bang))])

    out = {k: np.empty((n_episodes, n_samples))
           for k in ("q", "dq", "backlash", "dbacklash", "contact")}
    args = (tau, q0, dq0, out, backlash_deg, timestep, sample_time, physics)
    episodes = np.arange(n_episodes)
    if n_threads == 1:
        _simulate_episodes(episodes, *args)
    else:
        with concurrent.futures.ThreadPoolExecutor(n_threads) as pool:
            futures = [pool.submit(_simulate_episodes, episodes[w::n_threads], *args)
                       for w in range(n_threads)]
            for future in futures:
                future.result()  # re-raise a worker's error here
    return {"t": np.arange(n_samples) * sample_time, "q": out["q"], "dq": out["dq"],
            "tau": tau, "backlash": out["backlash"], "dbacklash": out["dbacklash"],
            "contact": out["contact"]}


def _check_memory(n_episodes: int, n_samples: int) -> None:
    """Refuse a dataset that cannot fit in memory before simulating any of it."""
    # six float64 channels, held about four times over (arrays, episodes, table, file)
    needed = 4 * 6 * 8 * n_episodes * n_samples
    try:
        available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):  # not every platform reports it
        return
    if needed > available:
        raise ConfigError(f"{n_episodes} episodes of {n_samples} samples need about "
                          f"{needed / 2**30:.1f} GiB of memory, {available / 2**30:.1f} GiB are "
                          "free; generate fewer episodes (or several datasets)")


def generate_pendulum_data(out_dir: str | Path, n_episodes: int = 360, seed: int = 0, *,
                           backlash: bool = True, episode_s: float = 10.0,
                           n_threads: int | None = None, bang_bang_episodes: int = 0) -> Path:
    """Simulate episodes with the MuJoCo pendulum and save them in the user-data format.

    Args:
        out_dir: target folder (``episodes.parquet`` + ``schema.json``).
        n_episodes: number of 10 s episodes (paper: 360).
        seed: seed of controls and initial states.
        backlash: False gives the no-backlash variant (sanity check: ``const_l`` ~ 0 error).
        episode_s: episode length (s).
        n_threads: simulation threads (default: all cores).
        bang_bang_episodes: this many more episodes with MPC-like bang-bang torques (ids
            ``bang_bang_<k>``; not in the paper, see :func:`~hypermpc.systems.pendulum.sim.
            generate_episodes`).
    """
    data = generate_episodes(n_episodes, seed, backlash_deg=15.0 if backlash else None,
                             episode_s=episode_s, n_threads=n_threads,
                             bang_bang_episodes=bang_bang_episodes)
    ids = [f"episode_{k}" for k in range(n_episodes)]
    ids += [f"bang_bang_{k}" for k in range(bang_bang_episodes)]
    episodes = [
        Episode(id=ids[k], t=data["t"],
                states=np.stack([data["q"][k], data["dq"][k]], axis=-1),
                controls=data["tau"][k][:, None],
                extras={"backlash": data["backlash"][k], "dbacklash": data["dbacklash"][k],
                        "contact": data["contact"][k]})
        for k in range(len(ids))
    ]
    schema = DatasetSchema(
        model="pendulum", sample_time=float(data["t"][1] - data["t"][0]),
        states={"q": "q", "dq": "dq"}, controls={"tau": "tau"},
        extras={"backlash": "backlash", "dbacklash": "dbacklash", "contact": "contact"},
        units={"q": "rad", "dq": "rad/s", "tau": "N m", "backlash": "rad",
               "dbacklash": "rad/s", "contact": "-"},
    )
    return save_dataset(out_dir, episodes, schema)
