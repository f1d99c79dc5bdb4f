"""``hypermpc improve``: learning from the closed loop (the paper's "Limitations", removed).

HyperPM is trained on data of one policy and deployed under another, the MPC. Each round of
``improve`` gives every improved controller its own closed loop's data (DAgger-style):

1. its current run drives the task from *training* initial conditions (a seed of their own
   per round, never the held-out one), and the episodes are logged at the predictor's
   sample rate (:func:`hypermpc.experiment.control.save_closed_loop_data`);
2. the original training episodes and every round's logs so far make the new training set
   (validation and test stay the original ones): each window counts the same, so the
   closed-loop share grows with the rounds;
3. the run is fine-tuned from its current weights, θ and input normalisation
   (``train --weights-from``) for ``epochs`` epochs;
4. every round's runs (round 0: the offline ones) drive the *held-out* initial conditions
   (the preset's seed) and are evaluated on the original test split.

Everything runs as jobs of the engine's pool; completed fine-tuning runs are reused, so an
interrupted ``improve`` run again resumes where it stopped (the closed loops are
deterministic and run again). Results: ``improve.json`` (``rounds``: one entry per round
with ``held_out`` → controller → the task's summary and ``prediction`` → controller →
``error_mean``), ``report.md`` and ``cost_by_round.png`` (the held-out cost and success
against the round).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

from hypermpc._io import atomic_write_json, atomic_write_text
from hypermpc.errors import ConfigError
from hypermpc.experiment.job_functions import ControlJob, TrainJob, control_job, train_job
from hypermpc.experiment.jobs import Job
from hypermpc.experiment.system import System

__all__ = ["ImproveSettings", "improve", "merge_job", "MergeJob"]

TRAINING_SEED = 1000
"""Round r's training initial conditions are those of seed ``TRAINING_SEED + r``."""


@dataclass(frozen=True)
class ImproveSettings:
    """What ``improve`` does.

    Attributes:
        rounds: rounds of data aggregation (≥ 1).
        controllers: the predictors improved (each on its own closed loop).
        episodes: closed-loop episodes logged per controller and round (None: the task's).
        epochs: fine-tuning epochs per round (None: a quarter of the preset's, at least 1).
        task: the closed-loop task (None: the system's first).
    """

    rounds: int = 3
    controllers: tuple[str, ...] = ("hyperpm", "const_l", "hd_l")
    episodes: int | None = None
    epochs: int | None = None
    task: str | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.rounds, int) and self.rounds >= 1):
            raise ConfigError(f"--rounds must be >= 1, got {self.rounds!r}")
        if self.episodes is not None and self.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {self.episodes!r}")
        if self.epochs is not None and self.epochs < 1:
            raise ConfigError(f"--epochs must be >= 1, got {self.epochs!r}")


@dataclass(frozen=True)
class MergeJob:
    """The original data and closed-loop logs as one dataset (:func:`merge_job`).

    Attributes:
        system: the system's reference.
        preset: the preset (its windows and split).
        original: the original dataset.
        logs: closed-loop dataset folders, in order.
        out_dir: the merged dataset's folder; its split is ``out_dir/split.json``.
    """

    system: str
    preset: str
    original: str
    logs: tuple[str, ...]
    out_dir: str


def merge_job(job: MergeJob) -> str:
    """Write the merged dataset and its split; returns the split file. The episodes keep
    their states and controls; extras and planned controls are dropped (the logs' extras
    are the plant's signals, not the original data's columns)."""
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
            added.append(f"cl{k}_{e.id}")
            episodes.append(Episode(added[-1], e.t, e.states, e.controls))
    schema = DatasetSchema(
        model=dataset.schema.model, sample_time=dataset.schema.sample_time,
        states=dict(dataset.schema.states), controls=dict(dataset.schema.controls))
    out = Path(job.out_dir)
    save_dataset(out, episodes, schema)
    split_file = out / "split.json"
    atomic_write_json(split_file, {"train": [*split["train"], *added], "val": split["val"],
                                   "test": split["test"]})
    return str(split_file)


def _epochs(preset, name: str, settings: ImproveSettings) -> int:
    if settings.epochs is not None:
        return settings.epochs
    return max(1, preset.train_config(name).epochs // 4)


def improve(system: System, run: Path, out: Path, settings: ImproveSettings, *,
            preset_name: str = "quick", pool, log=print, data: Path | None = None) -> dict:
    """Run the rounds into ``out`` from the reproduce folder ``run`` (its
    ``runs/<controller>``, and its ``data`` unless ``data`` is given, e.g. the shared data
    of a ``--seeds`` run's ``seed_S`` folder); writes and returns ``improve.json``'s
    content.

    Raises:
        ConfigError: ``run`` lacks a controller's run or the data, or a controller is not a
            predictor of the preset.
    """
    t0 = time.perf_counter()
    preset = system.preset(preset_name)
    decl = system.task(settings.task)
    original = Path(data) if data is not None else run / "data"
    if not original.exists():
        raise ConfigError(f"--run {run}: no data folder; point at a `hypermpc reproduce` "
                          "output folder or give --data")
    for name in settings.controllers:
        preset.spec(name)
        if not (run / "runs" / name).exists():
            raise ConfigError(f"--run {run}: no run of {name!r} in {run / 'runs'}; reproduce "
                              "the system first or drop it from --controllers")
    base = decl.settings_for(preset.name)
    episodes = settings.episodes or base.n_episodes
    # a task whose episodes come from data: held out on the test split, trained on the
    # training split's references (its seed does not choose them)
    task_data = str(original) if decl.needs_data else None

    def run_of(r: int, name: str) -> Path:
        return run / "runs" / name if r == 0 else out / f"round_{r}" / "runs" / name

    jobs = []
    for r in range(settings.rounds + 1):
        for name in settings.controllers:
            after = (f"train:{r}:{name}",) if r else ()
            jobs.append(Job(f"held_out:{r}:{name}", control_job, (ControlJob(
                system.ref, decl.name, preset.name, name, str(run_of(r, name)), data=task_data),),
                after=after, cost=2.0 * base.n_episodes))
            if r == settings.rounds:
                continue
            logs = [out / f"round_{k + 1}" / "logs" / name for k in range(r + 1)]
            jobs.append(Job(f"log:{r + 1}:{name}", control_job, (ControlJob(
                system.ref, decl.name, preset.name, name, str(run_of(r, name)),
                overrides={"seed": TRAINING_SEED + r + 1, "n_episodes": episodes},
                log_data=str(logs[-1]), data=task_data, split="train"),), after=after,
                cost=2.0 * episodes))
            merged = out / f"round_{r + 1}" / "data" / name
            jobs.append(Job(f"merge:{r + 1}:{name}", merge_job, (MergeJob(
                system.ref, preset.name, str(original), tuple(map(str, logs)), str(merged)),),
                after=tuple(f"log:{k + 1}:{name}" for k in range(r + 1)), cost=5.0))
            jobs.append(Job(f"train:{r + 1}:{name}", train_job, (TrainJob(
                system.ref, name, name, str(merged), str(run_of(r + 1, name)), preset.name,
                seed=0, reuse=True, epochs=_epochs(preset, name, settings),
                split_file=str(merged / "split.json"), weights_from=str(run_of(r, name))),),
                after=(f"merge:{r + 1}:{name}",), cost=50.0))
    log(f"improve {system.name}: {settings.rounds} round(s) of {episodes} closed-loop "
        f"episodes for {', '.join(settings.controllers)} on task {decl.name!r}, "
        f"on {pool.describe()}")
    outcomes = pool.run(jobs)
    failed = {n: o.error for n, o in outcomes.items() if not o.ok}
    results = {"system": system.name, "preset": preset.name, "task": decl.name,
               "run": str(run), "data": str(original),
               "settings": {**asdict(settings), "episodes": episodes,
                            "controllers": list(settings.controllers)},
               "rounds": [_round(r, settings, outcomes, run_of, original)
                          for r in range(settings.rounds + 1)],
               "failed_jobs": failed, "timing": {"total_s": time.perf_counter() - t0}}
    atomic_write_json(out / "improve.json", results)
    from hypermpc.evaluation.figures import plot_cost_by_round

    plot_cost_by_round(out / "cost_by_round.png", results["rounds"], settings.controllers,
                       title=f"{system.name}, task {decl.name!r}: held-out cost by round")
    atomic_write_text(out / "report.md", render_improve(results))
    return results


def _round(r: int, settings: ImproveSettings, outcomes: dict, run_of, original: Path) -> dict:
    from hypermpc.experiment.pipeline import evaluate_runs

    held = {n: outcomes[f"held_out:{r}:{n}"].result["summary"] for n in settings.controllers
            if outcomes[f"held_out:{r}:{n}"].ok}
    runs = [run_of(r, n) for n in settings.controllers
            if r == 0 or outcomes[f"train:{r}:{n}"].ok]
    evaluated = evaluate_runs(original, runs) if runs else {}
    names = [n for n in settings.controllers if r == 0 or outcomes[f"train:{r}:{n}"].ok]
    prediction = {n: {"error_mean": float(row["metrics"].error_mean)}
                  for n, row in zip(names, evaluated.values(), strict=True)}
    logged = {}
    for n in settings.controllers:
        o = outcomes.get(f"log:{r + 1}:{n}")
        if o is not None and o.ok:
            logged[n] = {"cost_mean": o.result["summary"]["cost_mean"]}
    return {"round": r, "held_out": held, "prediction": prediction,
            "training_loop": logged}


def render_improve(results: dict) -> str:
    """``report.md`` of an ``improve`` run: per round and controller the held-out cost,
    success and failed solves, and the error on the original test split."""
    rounds = results["rounds"]
    names = results["settings"]["controllers"]
    lines = [f"# {results['system']} — learning from the closed loop ({results['preset']} "
             "preset)", "",
             f"Task `{results['task']}`; {results['settings']['episodes']} closed-loop "
             "episodes per controller and round from training initial conditions; held-out: "
             "the preset's initial conditions. Cost mean (success, episodes with a failed "
             "solve) on the held-out ones; the test-split error of the original data.", "",
             "| round | " + " | ".join(f"`{n}` cost | `{n}` test error" for n in names) + " |",
             "|---|" + "---|---|" * len(names)]
    for row in rounds:
        cells = []
        for n in names:
            m, p = row["held_out"].get(n), row["prediction"].get(n)
            cells.append("—" if m is None else f"{m['cost_mean']:.4g} "
                         f"({100 * m['success_rate']:.0f} %, "
                         f"{100 * m['solver_failure_rate']:.0f} %)")
            cells.append("—" if p is None else f"{p['error_mean']:.4g}")
        lines.append(f"| {row['round']} | " + " | ".join(cells) + " |")
    if results["failed_jobs"]:
        lines += ["", "Failed jobs: " + "; ".join(f"`{n}`: {e}"
                                                  for n, e in results["failed_jobs"].items())]
    lines += ["", "![held-out cost by round](cost_by_round.png)", "",
              f"Total {results['timing']['total_s']:.0f} s. Raw numbers: `improve.json`.",
              ""]
    return "\n".join(lines)

