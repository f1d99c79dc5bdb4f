"""The swing-up's MPC step as the experiment runs it: its own OCP and solver settings, the
plant with backlash, HyperMPC's loop (``run_episode``), θ held at the model's nominal values.

The QPs that take many interior-point iterations come from the mismatch between model and
plant, so the step time of this loop, not of a loop on the nominal model (``mpc.py``), is the
one that says whether the controller keeps its 100 Hz period. Configurations: the uniform
grid of 350 intervals of 0.01 s and the graded grids of the same 3.5 s horizon
(``SwingUpConfig.coarse_nodes``), with the default solver settings and with a QP iteration
budget. Figures per configuration: solve median and p95, the fraction of steps over the
period, failed steps, successful episodes.

Usage: ``python benchmarks/swingup_mpc.py [--episodes 3]``; prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from hypermpc.models import PENDULUM
from hypermpc.mpc import HyperMPC, build_solver
from hypermpc.mpc.closed_loop import run_episode, summarise
from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig

CONFIGS = {"n350": {}, "coarse60": {"coarse_nodes": 60}, "coarse40": {"coarse_nodes": 40},
           "coarse60_budget20": {"coarse_nodes": 60, "qp_budget": 20}}
"""Name → ``SwingUpConfig`` fields; ``n350`` is the experiment's default."""


def episodes(config: SwingUpConfig, n_episodes: int) -> dict:
    """``summarise`` of ``n_episodes`` swing-ups of the task's own MPC with nominal θ."""
    task = SwingUp(config)
    solver = build_solver(task.ocp(), options=task.solver_options())
    theta = np.tile(PENDULUM.nominal, (solver.ocp.n_nodes, 1))
    controller = HyperMPC(solver, lambda *_: theta, history_length=5, planned_length=20,
                          sample_time=config.dt, nu=1, plan_controls=task.plan_controls)
    plant = task.make_plant()
    return summarise([run_episode(controller, plant, task, x0)
                      for x0 in task.initial_conditions()[:n_episodes]])


def run(n_episodes: int = 3, configs: dict | None = None) -> dict:
    """All figures of this benchmark as a flat dict (times in milliseconds)."""
    results = {"swingup_episodes": n_episodes}
    for name, fields in (configs or CONFIGS).items():
        s = episodes(replace(SwingUpConfig(), **fields), n_episodes)
        prefix = "swingup_mpc" if name == "n350" else f"swingup_{name}_mpc"
        results.update({f"{prefix}_step_ms": s["solve_ms_median"],
                        f"{prefix}_step_p95_ms": s["solve_ms_p95"],
                        f"{prefix}_over_period_fraction": s["over_period_step_fraction"],
                        f"{prefix}_failed_step_fraction": s["failed_step_fraction"],
                        f"{prefix}_success_rate": s["success_rate"]})
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3, help="swing-ups per configuration")
    args = parser.parse_args()
    print(json.dumps(run(args.episodes)))
