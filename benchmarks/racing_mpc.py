"""Racing MPC step time at the race's N = 80 (8 Frenet states, 2 commands, stage-wise θ).

The race's own task (``hypermpc.systems.racing.race``: the authors' cost, 80 intervals over
2.64 s, the real-time iteration with HPIPM called directly) drives the plant (slipx's double
track) on ``lab_monza`` (a circle of radius 2 m where the shared tracks are absent), one
control step per 30 ms period, warm started from the shifted plan. Three configurations,
timed per control step and excluding the plant: a constant θ trajectory (the solve alone,
``racing_mpc_solve_ms_n80``), the quick preset's untrained HyperPM feeding θ (the whole
HyperMPC step, inference and solve: ``racing_mpc_step_ms_n80`` and its p95
``racing_mpc_step_p95_ms_n80``; the inference alone ``racing_hyperpm_inference_ms_n80``;
its solve against the constant θ's ``racing_stagewise_over_const_ratio``),
and the residual model's OCP (``racing_res_mpc_step_ms_n80``: the network's weights are
parameters of every stage).

Usage: ``python benchmarks/racing_mpc.py [--steps 300]``; prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from hypermpc.models.car import SINGLE_TRACK
from hypermpc.mpc import build_solver
from hypermpc.mpc.closed_loop import run_episode
from hypermpc.mpc.controller import HyperMPC, PredictorParameters
from hypermpc.predictors import HistoryNormaliser, build_predictor
from hypermpc.systems.racing.race import Race, RaceConfig
from hypermpc.systems.racing.system import QUICK
from hypermpc.systems.racing.track import lab_track_dir

WARMUP = 10


def _track() -> str:
    folder = lab_track_dir()
    if folder is not None and (folder / "lab_monza.csv").exists():
        return str(folder / "lab_monza.csv")
    angle = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    rows = np.column_stack([2 * np.cos(angle), 2 * np.sin(angle), np.full(240, 0.3),
                            np.full(240, 0.3)])
    path = Path(tempfile.mkdtemp()) / "circle.csv"
    path.write_text("x_m,y_m,w_tr_right_m,w_tr_left_m\n"
                    + "\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    return str(path)


def _stats(ms) -> tuple[float, float]:
    ms = np.asarray(ms)[WARMUP:]
    return float(np.median(ms)), float(np.percentile(ms, 95))


def _controller(task, ocp, source, history: int, horizon: int) -> HyperMPC:
    return HyperMPC(build_solver(ocp, options=task.solver_options()), source,
                    history_length=history, planned_length=horizon, sample_time=0.01, nu=2,
                    plan_controls=task.plan_controls, delay=task.delay,
                    stage_data=task.ocp_parameters, initial_guess=task.initial_guess)


def run(steps: int = 300) -> dict:
    task = Race(RaceConfig(tracks=(_track(),), episode_s=steps * 0.03, n_episodes=1))
    x0 = task.initial_conditions()[0]
    results = {}

    def episode(controller):
        e = run_episode(controller, task.make_plant(), task, x0)
        return e, e.solve_ms, e.inference_ms

    ocp = task.ocp(SINGLE_TRACK)
    start = time.perf_counter()
    build_solver(ocp, options=task.solver_options())
    results["racing_mpc_build_s_n80"] = time.perf_counter() - start
    theta = np.tile(SINGLE_TRACK.nominal, (ocp.n_nodes, 1))
    e, solve, _ = episode(_controller(task, ocp, lambda *_: theta, QUICK.history,
                                      QUICK.horizon))
    results["racing_mpc_solve_ms_n80"], results["racing_mpc_solve_p95_ms_n80"] = _stats(solve)
    results["racing_mpc_failed_steps_n80"] = e.failed_steps

    rng = np.random.default_rng(0)
    normaliser = HistoryNormaliser.fit(
        SINGLE_TRACK, np.abs(rng.normal(2, 1, size=(64, QUICK.history, 3))),
        rng.uniform(0, 3, size=(64, QUICK.history, 2)))
    predictor = build_predictor(QUICK.spec("hyperpm"), SINGLE_TRACK, normaliser,
                                horizon=QUICK.horizon, key=jax.random.PRNGKey(0))
    source = PredictorParameters(predictor, n_nodes=ocp.n_nodes, dt=ocp.intervals,
                                 sample_time=0.01, horizon=QUICK.horizon, delay=task.delay)
    source(np.zeros((QUICK.history, 3)), np.zeros((QUICK.history, 2)),
           np.zeros((QUICK.horizon, 2)))  # compiled before the loop
    e, solve, inference = episode(_controller(task, ocp, source, QUICK.history, QUICK.horizon))
    results["racing_mpc_step_ms_n80"], results["racing_mpc_step_p95_ms_n80"] = \
        _stats(solve + inference)
    results["racing_hyperpm_inference_ms_n80"] = _stats(inference)[0]
    # the solve with HyperPM's stage-wise θ against the constant θ's, same run
    results["racing_stagewise_over_const_ratio"] = \
        _stats(solve)[0] / results["racing_mpc_solve_ms_n80"]
    results["racing_hyperpm_failed_steps_n80"] = e.failed_steps

    res = build_predictor(QUICK.spec("res"), SINGLE_TRACK, normaliser, horizon=QUICK.horizon,
                          key=jax.random.PRNGKey(1))
    res_ocp = task.ocp(res.model)
    res_theta = np.tile(np.asarray(res.theta_const, dtype=float), (res_ocp.n_nodes, 1))
    _, solve, _ = episode(_controller(task, res_ocp, lambda *_: res_theta, QUICK.history,
                                      QUICK.horizon))
    results["racing_res_mpc_step_ms_n80"], results["racing_res_mpc_step_p95_ms_n80"] = \
        _stats(solve)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    print(json.dumps(run(parser.parse_args().steps)))


if __name__ == "__main__":
    main()
