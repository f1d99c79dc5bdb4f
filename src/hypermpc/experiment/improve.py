"""``hypermpc improve``: learning from the closed loop (the paper's "Limitations", removed).

HyperPM is trained on data of one policy and deployed under another, the MPC. Each round of
``improve`` gives every improved controller its own closed loop's data (DAgger-style):

1. its current run drives the task from *training* initial conditions (a seed of their own
   per round, never the held-out one), and the episodes are logged at the predictor's
   sample rate (:func:`hypermpc.experiment.control.save_closed_loop_data`);
2. the original training episodes and every round's logs so far make the new training set
   (validation and test stay the original ones): each window counts the same, so the
   closed-loop share grows with the rounds (``log_weight`` copies of each logged episode
   weigh the logs more);
3. the run is fine-tuned from its current weights, θ and input normalisation
   (``train --weights-from``) for ``epochs`` epochs (at the preset's learning rate or
   ``lr``; with ``freeze_theta_const`` the anchor θ_const stays the offline run's);
4. with ``accept=better`` the fine-tuned run must first drive the round's training
   episodes better than the current run did, or the current run goes on
   (:mod:`hypermpc.experiment.improve_gate`);
5. every round's runs (round 0: the offline ones) drive the *held-out* initial conditions
   (the preset's seed) and are evaluated on the original test split and on the data of
   that held-out closed loop (what the predictor meets in deployment: the diagnosis when
   the closed-loop gain does not appear).

With ``future=planned`` the fine-tuning windows' horizon holds the plans the predictor was
given instead of the controls then applied (the paper's second limitation: the predictor
learns what happens to the plans it is actually given); the original episodes keep their
applied controls, which in open-loop data are what was planned. With several training seeds
(``seeds``), each seed's reproduce runs (``RUN/seed_S``) are improved with fine-tuning seed
``S`` into ``OUT/seed_S`` on one pool, and ``OUT/improve.json`` gives every number's mean and
standard deviation across seeds.

Everything runs as jobs of the engine's pool; completed fine-tuning runs are reused, so an
interrupted ``improve`` run again resumes where it stopped (the closed loops are
deterministic and run again). Results: ``improve.json`` (``rounds``: one entry per round
with ``held_out`` → controller → the task's summary, ``prediction`` → controller →
``error_mean`` on the original test split and ``closed_loop`` → controller → ``error_mean``
on the held-out closed loop's data), ``report.md``, ``cost_by_round.png`` (the held-out
cost and success against the round) and per training seed ``data_by_round.json`` (the
held-out loops' states and controls against the original data's,
:mod:`hypermpc.experiment.improve_data`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hypermpc._io import atomic_write_json
from hypermpc.data import FutureControls
from hypermpc.errors import ConfigError
from hypermpc.experiment.improve_data import from_improve
from hypermpc.experiment.improve_gate import Acceptance, GateJob, HeldOutJob, gate_job, held_out_job
from hypermpc.experiment.improve_report import render_improve, render_improve_seeds, write
from hypermpc.experiment.job_functions import ControlJob, TrainJob, control_job, train_job
from hypermpc.experiment.jobs import Job
from hypermpc.experiment.logged_data import SUMMARY_FILE
from hypermpc.experiment.seeds import across_seeds, prefixed
from hypermpc.experiment.system import System

__all__ = ["ImproveSettings", "improve", "merge_job", "MergeJob"]

TRAINING_SEED = 1000
"""Round r's training initial conditions are those of seed ``TRAINING_SEED + r``."""

_HELD_OUT = ("cost_mean", "success_rate", "solver_failure_rate")


@dataclass(frozen=True)
class ImproveSettings:
    """What ``improve`` does.

    Attributes:
        rounds: rounds of data aggregation (≥ 1).
        controllers: the predictors improved (each on its own closed loop).
        episodes: closed-loop episodes logged per controller and round (None: the task's).
        held_out: held-out episodes each round's runs drive, from the task's own seed
            (None: the task's number, so round 0 is ``reproduce``'s closed loop).
        epochs: fine-tuning epochs per round (None: a quarter of the preset's, at least 1).
        task: the closed-loop task (None: the system's first).
        future: the controls the fine-tuning windows' horizon holds: those applied, or the
            plans the predictor was given.
        log_weight: how many times each logged episode enters the training set (the mix:
            1 counts every window the same, original or logged).
        lr: the fine-tuning's learning rate (None: the preset's; its schedule restarts
            every round).
        freeze_theta_const: hold each run's θ_const at the offline run's values (HyperPM's
            anchor; a constant model then keeps its θ and only its validation is new).
        accept: which fine-tuned runs go on to the next round (:class:`Acceptance`).
    """

    rounds: int = 3
    controllers: tuple[str, ...] = ("hyperpm", "const_l", "hd_l")
    episodes: int | None = None
    held_out: int | None = None
    epochs: int | None = None
    task: str | None = None
    future: FutureControls = FutureControls.APPLIED
    log_weight: int = 1
    lr: float | None = None
    freeze_theta_const: bool = False
    accept: Acceptance = Acceptance.ALWAYS

    def __post_init__(self) -> None:
        if not (isinstance(self.rounds, int) and self.rounds >= 1):
            raise ConfigError(f"--rounds must be >= 1, got {self.rounds!r}")
        if self.episodes is not None and self.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {self.episodes!r}")
        if self.held_out is not None and self.held_out < 1:
            raise ConfigError(f"--held-out must be >= 1, got {self.held_out!r}")
        if self.epochs is not None and self.epochs < 1:
            raise ConfigError(f"--epochs must be >= 1, got {self.epochs!r}")
        if not (isinstance(self.log_weight, int) and self.log_weight >= 1):
            raise ConfigError(f"--log-weight must be an integer >= 1, got {self.log_weight!r}")
        if not self.controllers:
            raise ConfigError("--controllers: give at least one predictor")
        if self.lr is not None and not self.lr > 0:
            raise ConfigError(f"--lr must be > 0, got {self.lr!r}")
        try:
            object.__setattr__(self, "future", FutureControls(self.future))
        except ValueError:
            raise ConfigError(f"--future {self.future!r}: one of "
                              f"{[f.value for f in FutureControls]}") from None
        try:
            object.__setattr__(self, "accept", Acceptance(self.accept))
        except ValueError:
            raise ConfigError(f"--accept {self.accept!r}: one of "
                              f"{[a.value for a in Acceptance]}") from None


@dataclass(frozen=True)
class MergeJob:
    """The original data and closed-loop logs as one dataset (:func:`merge_job`).

    Attributes:
        system: the system's reference.
        preset: the preset (its windows and split).
        original: the original dataset.
        logs: closed-loop dataset folders, in order.
        out_dir: the merged dataset's folder; its split is ``out_dir/split.json``.
        planned: keep the logs' plans, for fine-tuning on planned controls (the original
            episodes have none: their plans are their applied controls).
        repeat: copies of each logged episode in the training split (its weight).
    """

    system: str
    preset: str
    original: str
    logs: tuple[str, ...]
    out_dir: str
    planned: bool = False
    repeat: int = 1


def merge_job(job: MergeJob) -> str:
    """Write the merged dataset and its split; returns the split file. The episodes keep
    their states and controls (and with ``planned`` their plans); extras are dropped (the
    logs' extras are the plant's signals, not the original data's columns)."""
    from hypermpc.data import DatasetSchema, Episode, load_dataset, save_dataset
    from hypermpc.experiment.registry import get_system
    from hypermpc.experiment.splits import load_system_data

    system = get_system(job.system)
    preset = system.preset(job.preset)
    dataset, split = load_system_data(system, job.original, preset)

    episodes = [Episode(e.id, e.t, e.states, e.controls) for e in dataset.episodes]
    added = []
    for k, folder in enumerate(job.logs):
        for e in load_dataset(folder, system.model).episodes:
            for j in range(job.repeat):
                added.append(f"cl{k}_{e.id}" + (f"_{j}" if j else ""))
                episodes.append(Episode(added[-1], e.t, e.states, e.controls,
                                        planned=e.planned if job.planned else None))
    schema = DatasetSchema(
        model=dataset.schema.model, sample_time=dataset.schema.sample_time,
        states=dict(dataset.schema.states), controls=dict(dataset.schema.controls))
    out = Path(job.out_dir)
    save_dataset(out, episodes, schema)
    split_file = out / "split.json"
    atomic_write_json(split_file, {"train": [*split["train"], *added], "val": split["val"],
                                   "test": split["test"]})
    return str(split_file)


def _fine_tuning(settings: ImproveSettings) -> dict | None:
    """The fine-tuning's settings that differ from the preset's (a run's override)."""
    out = {}
    if settings.lr is not None:
        out["lr"] = settings.lr
    if settings.freeze_theta_const:
        out["freeze_theta_const"] = True
    return out or None


def _epochs(preset, name: str, settings: ImproveSettings) -> int:
    if settings.epochs is not None:
        return settings.epochs
    return max(1, preset.train_config(name).epochs // 4)


@dataclass(frozen=True)
class _Plan:
    """One training seed's rounds: where its runs, logs and data lie, and its jobs' names."""

    run: Path
    out: Path
    original: Path
    seed: int
    prefix: str = ""

    def run_of(self, r: int, name: str) -> Path:
        return self.run / "runs" / name if r == 0 else \
            self.out / f"round_{r}" / "runs" / name

    def held_out_log(self, r: int, name: str) -> Path:
        return self.out / f"round_{r}" / "held_out" / name

    def candidate_of(self, r: int, name: str) -> Path:
        """Where round ``r``'s fine-tuning writes a run the gate has yet to accept."""
        return self.out / f"round_{r}" / "candidates" / name


def _made(r: int, name: str, settings: ImproveSettings) -> str:
    """The job that writes round ``r``'s run of ``name`` (r ≥ 1)."""
    return f"{'gate' if settings.accept is Acceptance.BETTER else 'train'}:{r}:{name}"


def improve(system: System, run: Path, out: Path, settings: ImproveSettings, *,
            preset_name: str = "quick", pool, log=print, data: Path | None = None,
            seeds: Sequence[int] | None = None) -> dict:
    """Run the rounds into ``out`` from the reproduce folder ``run`` (its
    ``runs/<controller>``, and its ``data`` unless ``data`` is given, e.g. the shared data
    of a ``--seeds`` run's ``seed_S`` folder); writes and returns ``improve.json``'s
    content. With ``seeds``, ``run`` is a ``reproduce --seeds`` folder: seed ``S``'s runs
    (``run/seed_S``, data ``run/data``) are improved into ``out/seed_S`` and ``out``'s
    files give the mean and standard deviation across seeds.

    Raises:
        ConfigError: ``run`` lacks a controller's run or the data, or a controller is not a
            predictor of the preset.
    """
    t0 = time.perf_counter()
    preset = system.preset(preset_name)
    decl = system.task(settings.task)
    for name in settings.controllers:
        preset.spec(name)
    if seeds is None:
        plans = [_Plan(run, out, Path(data) if data is not None else run / "data", 0)]
    else:
        if not seeds or len(set(seeds)) != len(seeds):
            raise ConfigError(f"--seeds {list(seeds)}: give distinct seeds")
        shared = Path(data) if data is not None else run / "data"
        plans = [_Plan(run / f"seed_{s}", out / f"seed_{s}", shared, s, f"seed_{s}/")
                 for s in seeds]
    for plan in plans:
        _check_run(plan, settings)
    base = decl.settings_for(preset.name)
    episodes = settings.episodes or base.n_episodes
    held_episodes = settings.held_out or base.n_episodes
    jobs = [j for plan in plans for j in prefixed(
        _jobs(system, preset, decl, plan, settings, episodes, held_episodes), plan.prefix)]
    log(f"improve {system.name}: {settings.rounds} round(s) of {episodes} closed-loop "
        f"episodes for {', '.join(settings.controllers)} on task {decl.name!r}"
        f" ({held_episodes} held out)"
        + (f", training seeds {list(seeds)}" if seeds is not None else "")
        + f", fine-tuning on the {settings.future.value} controls, on {pool.describe()}")
    outcomes = pool.run(jobs)
    head = {"system": system.name, "preset": preset.name, "task": decl.name,
            "settings": {**asdict(settings), "episodes": episodes,
                         "held_out": held_episodes,
                         "controllers": list(settings.controllers),
                         "future": settings.future.value, "accept": settings.accept.value}}
    per_seed = {}
    for plan in plans:
        mine = {n[len(plan.prefix):]: o for n, o in outcomes.items()
                if n.startswith(plan.prefix)}
        results = {**head, "run": str(plan.run), "data": str(plan.original),
                   "seed": plan.seed,
                   "rounds": [_round(r, settings, mine, plan) for r in range(settings.rounds + 1)],
                   "failed_jobs": {n: o.error for n, o in mine.items() if not o.ok},
                   "timing": {"total_s": time.perf_counter() - t0}}
        write(plan.out, results, settings.controllers,
              f"{system.name}, task {decl.name!r}: held-out cost by round", render_improve)
        from_improve(plan.out, system)  # what each round's held-out loop drove like
        per_seed[plan.seed] = results
    if seeds is None:
        return per_seed[0]
    seeds = list(seeds)
    summary = {**head, "run": str(run), "data": str(plans[0].original), "seeds": seeds,
               "folders": {str(s): f"seed_{s}" for s in seeds},
               "rounds": _across(per_seed, seeds, settings),
               "failed_jobs": {f"seed_{s}/{n}": e for s, p in per_seed.items()
                               for n, e in p["failed_jobs"].items()},
               "timing": {"total_s": time.perf_counter() - t0}}
    write(out, summary, settings.controllers,
          f"{system.name}, task {decl.name!r}: held-out cost by round, seeds {seeds}",
          render_improve_seeds, spread=True)
    return summary


def _check_run(plan: _Plan, settings: ImproveSettings) -> None:
    if plan.prefix and not plan.run.is_dir():
        raise ConfigError(f"--run {plan.run.parent}: no {plan.run.name} folder; with --seeds "
                          "point at a `hypermpc reproduce --seeds` output folder (its "
                          "seed_S/runs and data)")
    if not plan.original.exists():
        raise ConfigError(f"--run {plan.run}: no data folder; point at a `hypermpc reproduce` "
                          "output folder or give --data")
    for name in settings.controllers:
        if not (plan.run / "runs" / name).exists():
            raise ConfigError(f"--run {plan.run}: no run of {name!r} in {plan.run / 'runs'}; "
                              "reproduce the system first (with the same --seeds) or drop it "
                              "from --controllers")


def _jobs(system, preset, decl, plan: _Plan, settings: ImproveSettings, episodes: int,
          held_episodes: int) -> list[Job]:
    # a task whose episodes come from data: held out on the test split, trained on the
    # training split's references (its seed does not choose them)
    task_data = str(plan.original) if decl.needs_data else None
    planned = settings.future is FutureControls.PLANNED
    held = {"n_episodes": settings.held_out} if settings.held_out is not None else None
    jobs = []
    for r in range(settings.rounds + 1):
        for name in settings.controllers:
            after = (_made(r, name, settings),) if r else ()
            held_out = ControlJob(
                system.ref, decl.name, preset.name, name, str(plan.run_of(r, name)),
                overrides=held, data=task_data, log_data=str(plan.held_out_log(r, name)))
            if r and settings.accept is Acceptance.BETTER:  # a kept current run: no rerun
                fn, args = held_out_job, HeldOutJob(held_out,
                                                    str(plan.held_out_log(r - 1, name)))
            else:
                fn, args = control_job, held_out
            jobs.append(Job(f"held_out:{r}:{name}", fn, (args,), after=after,
                            cost=2.0 * held_episodes))
            if r == settings.rounds:
                continue
            logs = [plan.out / f"round_{k + 1}" / "logs" / name for k in range(r + 1)]
            jobs.append(Job(f"log:{r + 1}:{name}", control_job, (ControlJob(
                system.ref, decl.name, preset.name, name, str(plan.run_of(r, name)),
                overrides={"seed": TRAINING_SEED + r + 1, "n_episodes": episodes},
                log_data=str(logs[-1]), data=task_data, split="train"),), after=after,
                cost=2.0 * episodes))
            merged = plan.out / f"round_{r + 1}" / "data" / name
            jobs.append(Job(f"merge:{r + 1}:{name}", merge_job, (MergeJob(
                system.ref, preset.name, str(plan.original), tuple(map(str, logs)),
                str(merged), planned=planned, repeat=settings.log_weight),),
                after=tuple(f"log:{k + 1}:{name}" for k in range(r + 1)), cost=5.0))
            gated = settings.accept is Acceptance.BETTER
            tuned = plan.candidate_of(r + 1, name) if gated else plan.run_of(r + 1, name)
            jobs.append(Job(f"train:{r + 1}:{name}", train_job, (TrainJob(
                system.ref, name, name, str(merged), str(tuned),
                preset.name, seed=plan.seed, reuse=True, epochs=_epochs(preset, name, settings),
                split_file=str(merged / "split.json"),
                weights_from=str(plan.run_of(r, name)), future=settings.future,
                override=_fine_tuning(settings)),),
                after=(f"merge:{r + 1}:{name}",), cost=50.0))
            if gated:  # the candidate drives the episodes the current run just logged
                jobs.append(Job(f"gate:{r + 1}:{name}", gate_job, (GateJob(
                    ControlJob(system.ref, decl.name, preset.name, name, str(tuned),
                               overrides={"seed": TRAINING_SEED + r + 1,
                                          "n_episodes": episodes},
                               data=task_data, split="train"),
                    str(plan.run_of(r, name)), str(logs[-1] / SUMMARY_FILE),
                    str(plan.run_of(r + 1, name))),),
                    after=(f"train:{r + 1}:{name}", f"log:{r + 1}:{name}"),
                    cost=2.0 * episodes))
    return jobs


def _round(r: int, settings: ImproveSettings, outcomes: dict, plan: _Plan) -> dict:
    from hypermpc.experiment.pipeline import OtherDataWarning, evaluate_runs

    held = {n: outcomes[f"held_out:{r}:{n}"].result["summary"] for n in settings.controllers
            if outcomes[f"held_out:{r}:{n}"].ok}
    names = [n for n in settings.controllers
             if r == 0 or outcomes[_made(r, n, settings)].ok]
    evaluated = evaluate_runs(plan.original, [plan.run_of(r, n) for n in names]) \
        if names else {}
    prediction = {n: {"error_mean": float(row["metrics"].error_mean)}
                  for n, row in zip(names, evaluated.values(), strict=True)}
    theta = {n: theta_const(row["predictor"], row["config"])
             for n, row in zip(names, evaluated.values(), strict=True)}
    closed_loop = {}  # each run on the data of its own held-out closed loop
    for n in names:
        if n not in held:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OtherDataWarning)
            [row] = evaluate_runs(plan.held_out_log(r, n), [plan.run_of(r, n)],
                                  split="all").values()
        closed_loop[n] = {"error_mean": float(row["metrics"].error_mean)}
    logged = {}
    for n in settings.controllers:
        o = outcomes.get(f"log:{r + 1}:{n}")
        if o is not None and o.ok:
            logged[n] = {"cost_mean": o.result["summary"]["cost_mean"]}
    acceptance = {}  # the gate's comparison on the round's training episodes
    for n in settings.controllers:
        o = outcomes.get(f"gate:{r}:{n}")
        if o is not None and o.ok:
            d = o.result
            acceptance[n] = {"accepted": float(d["accepted"]),
                             "candidate_cost": d["candidate"]["cost_mean"],
                             "current_cost": d["current"]["cost_mean"]}
    return {"round": r, "held_out": held, "prediction": prediction,
            "closed_loop": closed_loop, "training_loop": logged, "theta_const": theta,
            **({"acceptance": acceptance} if acceptance else {})}


def theta_const(predictor, config) -> dict[str, float]:
    """A run's constant parameters by name: what a constant model holds, what HyperPM's
    trajectory is anchored to (``θ = θ_const·(1 + Δ_max·tanh(·))``), what the residual and
    history models start from — the first thing fine-tuning on closed-loop data can move
    away from the physics."""
    values = np.asarray(predictor.theta_const, dtype=float)
    return dict(zip(config.model_signature["parameters"], map(float, values), strict=True))


def _across(per_seed: dict[int, dict], seeds: list[int], settings: ImproveSettings
            ) -> list[dict]:
    """The rounds of every seed as one: each number's mean and std across seeds."""
    sections = {"held_out": _HELD_OUT, "prediction": ("error_mean",),
                "closed_loop": ("error_mean",), "training_loop": ("cost_mean",),
                "theta_const": None,  # None: every field the rows have
                "acceptance": ("accepted", "candidate_cost", "current_cost")}
    out = []
    for r in range(settings.rounds + 1):
        rows = [per_seed[s]["rounds"][r] for s in seeds]
        row: dict = {"round": r}
        for key, fields in sections.items():
            names = [n for n in settings.controllers if any(n in x.get(key, {}) for x in rows)]
            if key == "acceptance" and not names:
                continue  # ungated rounds have no comparison
            row[key] = {n: {f: across_seeds([x.get(key, {}).get(n, {}).get(f) for x in rows],
                                            seeds)
                            for f in fields or dict.fromkeys(
                                f for x in rows for f in x.get(key, {}).get(n, {}))}
                        for n in names}
        out.append(row)
    return out
