"""Throughput of the pendulum dataset generator against a bare ``mj_step`` loop.

Both run on the same MuJoCo model (pendulum with 15° backlash, RK4, 1e-4 s) in the same
process, so their ratio is meaningful on any machine; the target is a speed-up >= 1.5 on a
2-core CPU. Run ``python benchmarks/datagen.py``; it prints one JSON line.
"""

from __future__ import annotations

import json
import os
import time

import mujoco

from hypermpc.systems.pendulum import build_pendulum_xml, generate_episodes

BACKLASH_DEG = 15.0
TIMESTEP = 1e-4
SAMPLE_TIME = 0.01
EPISODE_S = 10.0


def _bare_mj_step(n_steps: int) -> float:
    """Simulated seconds per wall second of a single-thread Python loop of ``mj_step``."""
    model = mujoco.MjModel.from_xml_string(build_pendulum_xml(BACKLASH_DEG, TIMESTEP))
    data = mujoco.MjData(model)
    data.qvel[0] = 5.0  # swinging, so the backlash stop is hit and released as in the data
    data.ctrl[0] = 0.5
    start = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(model, data)
    return n_steps * TIMESTEP / (time.perf_counter() - start)


def run(n_episodes: int = 24, seed: int = 0) -> dict:
    """Measure the generator and the bare loop in one run.

    Returns:
        ``datagen_sim_s_per_wall_s``, ``bare_mj_step_sim_s_per_wall_s`` (mean of one run
        before and one after the generator), their ratio ``datagen_speedup_vs_bare_mj_step``,
        ``n_threads`` and the settings used.
    """
    n_threads = os.cpu_count() or 1
    n_bare = 200_000  # 20 simulated seconds, ~2 s wall
    bare_before = _bare_mj_step(n_bare)
    start = time.perf_counter()
    episodes = generate_episodes(n_episodes, seed, backlash_deg=BACKLASH_DEG,
                                 episode_s=EPISODE_S, sample_time=SAMPLE_TIME,
                                 timestep=TIMESTEP, n_threads=n_threads)
    wall = time.perf_counter() - start
    bare_after = _bare_mj_step(n_bare)
    # T samples need T - 1 sample periods of physics.
    simulated = n_episodes * (episodes["t"].size - 1) * SAMPLE_TIME
    datagen = simulated / wall
    bare = 0.5 * (bare_before + bare_after)
    return {
        "datagen_sim_s_per_wall_s": round(datagen, 3),
        "bare_mj_step_sim_s_per_wall_s": round(bare, 3),
        "datagen_speedup_vs_bare_mj_step": round(datagen / bare, 3),
        "n_threads": n_threads,
        "n_episodes": n_episodes,
        "datagen_wall_s": round(wall, 3),
        "timestep_s": TIMESTEP,
        "mujoco_version": mujoco.__version__,
    }


if __name__ == "__main__":
    print(json.dumps(run()))
