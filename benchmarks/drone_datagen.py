"""Throughput of the drone dataset generator against a bare ``mj_step`` loop on its scene.

The generator (cascaded PID in Python, one MuJoCo ``MjData`` per thread, RK4 at 1e-3 s,
100 Hz samples) and a single-thread Python loop of ``mj_step`` on the same hovering
quadrotor and rope run in the same process, so their ratio is meaningful on any machine.
The target: the paper's 300 episodes of 20 s in at most 2–3 minutes on 2 cores, i.e.
>= 35 simulated s per wall s. Run ``python benchmarks/drone_datagen.py [n_episodes]``; it
prints one JSON line (``n_episodes`` defaults to 24, 300 reproduces the full dataset).
"""

from __future__ import annotations

import json
import os
import sys
import time

import mujoco
import numpy as np

from hypermpc.systems.drone import DroneSimulator, generate_episodes

EPISODE_S = 20.0
SAMPLE_TIME = 0.01
TIMESTEP = 1e-3


def _bare_mj_step(n_samples: int) -> float:
    """Simulated seconds per wall second of ``mj_step(nstep=10)`` on the hovering scene."""
    sim = DroneSimulator(timestep=TIMESTEP, sample_time=SAMPLE_TIME)
    sim.data.ctrl[:4] = sim.model.body_mass.sum() * 9.81 / 4
    start = time.perf_counter()
    for _ in range(n_samples):
        mujoco.mj_step(sim.model, sim.data, nstep=sim.substeps)
    return n_samples * SAMPLE_TIME / (time.perf_counter() - start)


def run(n_episodes: int = 24, seed: int = 0) -> dict:
    """Measure the generator and the bare loop in one run.

    Returns:
        ``drone_datagen_sim_s_per_wall_s``, ``drone_bare_mj_step_sim_s_per_wall_s`` (mean of one
        run before and one after the generator), their ratio, the wall time, the projected
        wall time of 300 episodes, the rope's largest stretch, the redrawn episodes and the
        settings used.
    """
    n_threads = os.cpu_count() or 1
    bare_before = _bare_mj_step(2000)
    start = time.perf_counter()
    data = generate_episodes(n_episodes, seed, episode_s=EPISODE_S, sample_time=SAMPLE_TIME,
                             timestep=TIMESTEP, n_threads=n_threads)
    wall = time.perf_counter() - start
    bare_after = _bare_mj_step(2000)
    simulated = n_episodes * (data["t"].size - 1) * SAMPLE_TIME  # T samples: T - 1 periods
    datagen, bare = simulated / wall, 0.5 * (bare_before + bare_after)
    distance = np.linalg.norm(data["payload_position"] - data["states"][..., :3], axis=-1)
    return {
        "drone_datagen_sim_s_per_wall_s": round(datagen, 2),
        "drone_bare_mj_step_sim_s_per_wall_s": round(bare, 2),
        "drone_datagen_speedup_vs_bare_mj_step": round(datagen / bare, 3),
        "drone_datagen_wall_s": round(wall, 2),
        "drone_datagen_300_episodes_wall_s": round(300 * EPISODE_S / datagen, 1),
        "rope_stretch_max": float(distance.max() - 1.0),
        "altitude_range_m": [float(data["states"][..., 2].min()),
                             float(data["states"][..., 2].max())],
        "episodes_redrawn": int(np.count_nonzero(data["redraws"])),
        "drone_datagen_n_threads": n_threads,
        "drone_datagen_n_episodes": n_episodes,
        "drone_timestep_s": TIMESTEP,
        "mujoco_version": mujoco.__version__,
    }


if __name__ == "__main__":
    print(json.dumps(run(int(sys.argv[1]) if len(sys.argv) > 1 else 24)))
