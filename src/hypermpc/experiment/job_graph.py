"""The job graph of one experiment: every predictor's training, the oracles' data and base
models, and every controller's episodes, each waiting only for what it needs.

The costs are rough run times, used only to start the longest chain first.
"""

from __future__ import annotations

from pathlib import Path

from hypermpc.experiment.job_functions import (
    ControlJob,
    GenerateJob,
    TrainJob,
    control_job,
    generate_job,
    train_job,
)
from hypermpc.experiment.jobs import Job
from hypermpc.experiment.system import Preset, System
from hypermpc.mpc.closed_loop import TaskSettings

__all__ = ["experiment_jobs", "train_cost", "control_cost"]


def train_cost(preset: Preset, name: str) -> float:
    """A rough run time of training ``name`` (s on a laptop core), only to order the jobs."""
    config, spec = preset.train_config(name), preset.spec(name)
    steps = config.epochs * (config.steps_per_epoch or 20)
    per_step = 0.005 if spec.mode == "single" else 0.03
    # the residual network is evaluated inside every RK4 stage of the rollout
    return steps * per_step * (2.0 if spec.kind == "residual" else 1.0)


def control_cost(settings: TaskSettings) -> float:
    """A rough run time of one controller's episodes (s), only to order the jobs (a graded
    grid's ``coarse_nodes`` where a task has one)."""
    nodes = getattr(settings, "coarse_nodes", None) or settings.n_nodes
    return 3.5e-5 * settings.n_episodes * settings.n_steps * nodes


def experiment_jobs(system: System, preset: Preset, out: Path, data_path: Path, seed: int,
                    reuse: bool, overwrite: bool, verbose: bool) -> list[Job]:
    """The jobs of one experiment into ``out``: ``train:<predictor>``, the oracles'
    ``data:<oracle>`` and ``train:<oracle>_base``, ``control:<task>:<controller>``."""
    runs = out / "runs"
    ref, pname = system.ref, preset.name

    def train(name: str, spec: str, data: Path, run_dir: Path, init: str | None) -> TrainJob:
        return TrainJob(system=ref, name=name, spec=spec, data=str(data), run_dir=str(run_dir),
                        preset=pname, seed=seed, init_run=init, reuse=reuse, verbose=verbose)

    jobs = []
    for spec in preset.predictors:
        init = str(runs / spec.init_from) if spec.init_from else None
        jobs.append(Job(f"train:{spec.name}", train_job,
                        (train(spec.name, spec.name, data_path, runs / spec.name, init),),
                        after=(f"train:{spec.init_from}",) if spec.init_from else (),
                        cost=train_cost(preset, spec.name)))
    for decl in system.tasks:
        cost = control_cost(decl.settings_for(pname))
        for controller in decl.controllers:
            oracle = decl.oracle(controller)
            if oracle is None:
                base, after, run_dir = controller, f"train:{controller}", runs / controller
            elif oracle.data is None:
                base, after, run_dir = oracle.base, f"train:{oracle.base}", runs / oracle.base
            else:
                base, after = oracle.base, f"train:{oracle.name}_base"
                run_dir = runs / f"{oracle.name}_base"
                data = out / f"data_{oracle.name}"
                episodes = oracle.episodes.get(pname, preset.n_episodes)
                jobs.append(Job(f"data:{oracle.name}", generate_job,
                                (GenerateJob(system=ref, out_dir=str(data), n_episodes=episodes,
                                             seed=seed + 1, options=dict(oracle.data),
                                             overwrite=overwrite),),
                                cost=0.6 * episodes))
                jobs.append(Job(after, train_job,
                                (train(f"{oracle.name}_base", base, data, run_dir, None),),
                                after=(f"data:{oracle.name}",), cost=train_cost(preset, base)))
            if base not in preset.names:
                continue
            jobs.append(Job(f"control:{decl.name}:{controller}", control_job,
                            (ControlJob(system=ref, task=decl.name, preset=pname,
                                        controller=controller, run_dir=str(run_dir),
                                        oracle=None if oracle is None else oracle.name,
                                        data=str(data_path)),),
                            after=(after,), cost=cost))
    return jobs
