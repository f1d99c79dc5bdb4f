"""``hypermpc sweep``: one predictor trained once per value of one setting, on the engine's
job pool (so on Ray too), each run evaluated on the test split.

The setting is a field of the predictor's specification (``n_reg``, ``batch_size``), of its
architecture (``sigma_robust``, ``gru_size``, ``n_control_points``, ``delta_max``, ...) or of
its optimisation (``lr``, ``weight_decay``, ``clip``, ``epochs``). Each value's run is an
ordinary run directory (``OUT/runs/<field>=<value>``; its configuration records the value),
so ``evaluate``, ``control`` and ``--reuse-runs`` work on it as on any other. A system
with an anticipation section (its simulator knows what the parameters should have been)
has each run's predicted parameters scored against that truth too.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from hypermpc._env import environment
from hypermpc._io import FolderLock, atomic_write_json, atomic_write_text
from hypermpc.errors import ConfigError
from hypermpc.evaluation.metrics import paired_win_rate
from hypermpc.evaluation.report import prediction_section
from hypermpc.experiment.job_functions import TrainJob, train_job
from hypermpc.experiment.jobs import Job, JobPool
from hypermpc.experiment.pipeline import evaluate_runs
from hypermpc.experiment.report import training_status
from hypermpc.experiment.reproduction import resolve_data
from hypermpc.experiment.system import (
    TRAIN_FIELDS,
    WINDOW_FIELDS,
    System,
    sweep_fields,
    with_override,
    with_window,
)
from hypermpc.predictors import PredictorSpec
from hypermpc.training.config import TrainConfig

__all__ = ["sweep", "sweep_fields", "with_override", "parse_values"]

def parse_values(spec: PredictorSpec, train: TrainConfig, field: str, text: str,
                 history: int = 1) -> list:
    """The comma-separated ``text`` as values of ``field``'s type (int, float or bool);
    ``history`` is the preset's (the type of a ``history`` sweep)."""
    current = (getattr(train, field) if field in TRAIN_FIELDS
               else history if field in WINDOW_FIELDS else sweep_fields(spec).get(field))
    with_override(spec, train, field, current)  # an unknown field fails here
    kind = type(current)
    values = []
    for raw in (v.strip() for v in text.split(",") if v.strip()):
        try:
            if kind is bool:
                if raw.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                values.append(raw.lower() in ("true", "1"))
            else:
                values.append(kind(float(raw)) if kind is int and float(raw).is_integer()
                              else kind(raw))
        except ValueError:
            raise ConfigError(f"--set {field}={text}: {raw!r} is not a {kind.__name__}") from None
    if not values:
        raise ConfigError(f"--set {field}=...: give at least one value, e.g. {field}=0.05,0.2")
    if len(set(values)) != len(values):
        raise ConfigError(f"--set {field}={text}: a value appears twice")
    return values


def _run_name(field: str, value) -> str:
    return f"{field}={value:g}" if isinstance(value, float) else f"{field}={value}"


def sweep(system: System, predictor: str, field: str, values: list, out: str | Path, *,
          preset_name: str = "quick", data_path=None, seed: int = 0,
          init_run: str | Path | None = None, pool: JobPool, reuse_runs: bool = False,
          log=print) -> dict:
    """Train ``predictor`` once per value of ``field`` and evaluate every run.

    Args:
        system: the system.
        predictor: a predictor name of the preset.
        field: the setting to vary (:func:`sweep_fields`, or ``lr``, ``weight_decay``,
            ``clip``, ``epochs``).
        values: its values (:func:`parse_values` parses them from the command line).
        out: output folder: ``sweep.json``, ``sweep.md``, ``runs/`` (and ``data/``).
        preset_name: the preset of every other setting.
        data_path: the data (default as for ``reproduce``).
        seed: training seed (and data seed of a simulated system).
        init_run: a trained run whose θ initialises the predictor (default: its
            ``init_from`` predictor is trained first, into ``OUT/runs/<init_from>``).
        pool: the job pool.
        reuse_runs: keep completed runs of the same configuration and data.
        log: one-line status printer.

    Returns:
        The ``sweep.json`` payload.
    """
    t0 = time.perf_counter()
    out = Path(out)
    preset = system.preset(preset_name)
    spec = preset.spec(predictor)
    for value in values:
        with_override(spec, preset.train_config(predictor), field, value)
        with_window(preset, {field: value})  # a history too short fails here, not in a job
    runs = out / "runs"
    with FolderLock(out, "sweep folder"):
        data = resolve_data(system, preset, out, data_path, seed, log)
        jobs, after = [], ()
        if spec.init_from and init_run is None:
            init_run = runs / spec.init_from
            jobs.append(Job(f"train:{spec.init_from}", train_job, (TrainJob(
                system=system.ref, name=spec.init_from, spec=spec.init_from, data=str(data),
                run_dir=str(init_run), preset=preset.name, seed=seed, reuse=reuse_runs),)))
            after = (f"train:{spec.init_from}",)
        for value in values:
            name = _run_name(field, value)
            jobs.append(Job(f"train:{name}", train_job, (TrainJob(
                system=system.ref, name=name, spec=predictor, data=str(data),
                run_dir=str(runs / name), preset=preset.name, seed=seed,
                init_run=None if init_run is None else str(init_run), reuse=reuse_runs,
                override={field: value}),), after=after))
        log(f"sweep of {predictor}'s {field} over {', '.join(map(str, values))}: "
            f"{len(jobs)} runs on {pool.describe()}")
        outcomes = pool.run(jobs, on_done=lambda o: log(
            f"  {o.name}: " + (f"best validation error {o.result['best_val_error']:.4g} "
                               f"({o.seconds:.0f} s, {training_status(o.result)})" if o.ok
                               else o.error)))
        trained = [v for v in values if outcomes[f"train:{_run_name(field, v)}"].ok]
        rows = {}
        if trained:  # every run may have failed: the report then says why
            evaluations = evaluate_runs(data, [runs / _run_name(field, v) for v in trained])
            # rows in the order given (their names depend on how many runs share a predictor)
            rows = dict(zip([_run_name(field, v) for v in trained], prediction_section(
                {n: r["metrics"] for n, r in evaluations.items()}).values(), strict=True))
            scored = _anticipation(system, predictor, evaluations.values())
            rows = {name: {**row, **({} if scored is None else {"anticipation": a})}
                    for (name, row), a in zip(rows.items(), scored or rows, strict=True)}
            for name, paired in _paired_by_class(system, list(rows),
                                                 list(evaluations.values())).items():
                rows[name]["paired"] = paired
        payload = {
            "system": system.name, "preset": preset.name, "predictor": predictor,
            "field": field, "values": values, "seed": seed, "data": str(data),
            "runs": {name: {"value": v, "best_val_error": result["best_val_error"],
                            "status": result["status"], "reused": result["reused"],
                            "test": rows.get(name)}
                     for v in trained
                     for name in [_run_name(field, v)]
                     for result in [outcomes[f"train:{name}"].result]},
            "failed_jobs": {n: o.error for n, o in outcomes.items() if not o.ok},
            "timing": {"total_s": time.perf_counter() - t0, "executor": pool.describe(),
                       "jobs_s": {n: o.seconds for n, o in outcomes.items() if o.ok}},
            "environment": environment()}
        atomic_write_json(out / "sweep.json", payload)
        atomic_write_text(out / "sweep.md", render_sweep(system, payload))
    log(f"wrote {out / 'sweep.json'} and {out / 'sweep.md'}")
    return payload


def _anticipation(system: System, predictor: str, evaluations) -> list[dict] | None:
    """Each run's row of the system's anticipation section (None without one), scored as
    ``predictor``, with the section's ``truth_held`` row beside it for reference."""
    section = next((s for s in system.sections if s.key == "anticipation"), None)
    if section is None:
        return None
    scored = []
    for evaluation in evaluations:
        # what the section reads of an experiment: the system, the data's sample time and
        # the evaluation, under the predictor's own name
        schema = SimpleNamespace(sample_time=evaluation["config"].sample_time)
        computed = section.compute(SimpleNamespace(
            system=system, dataset=SimpleNamespace(schema=schema),
            evaluations={predictor: evaluation})) or {}
        row = {k: v for k, v in computed.get(predictor, {}).items() if not k.startswith("_")}
        scored.append(row | ({"truth_held": computed["truth_held"]}
                             if "truth_held" in computed else {}))
    return scored


def _paired_by_class(system: System, names: list[str], evaluations: list[dict]
                     ) -> dict[str, dict]:
    """Each run after the first against the first, window by window, in every window class
    of the system and over all windows: the windows, the ratio of the mean errors and the
    fraction of windows where this run's error is the lower. Only runs on the same windows
    are compared (a history sweep cuts other windows)."""
    if not system.window_classes or len(evaluations) < 2:
        return {}
    first = evaluations[0]
    windows = first["windows"]
    masks = {"all": np.ones(len(windows.start), bool)} | {
        c.name: np.asarray(c.select(windows), bool) for c in system.window_classes}
    out = {}
    for name, evaluation in zip(names[1:], evaluations[1:], strict=True):
        other = evaluation["windows"]
        if not (np.array_equal(other.episode, windows.episode)
                and np.array_equal(other.start, windows.start)):
            continue
        errors, reference = np.asarray(evaluation["errors"]), np.asarray(first["errors"])
        out[name] = {"against": names[0], **{
            label: {"windows": int(m.sum()),
                    "error_ratio": (float(errors[m].mean() / reference[m].mean())
                                    if m.any() else None),
                    "win_rate": paired_win_rate(errors[m], reference[m]) if m.any() else None}
            for label, m in masks.items()}}
    return out


def render_sweep(system: System, payload: dict) -> str:
    """``sweep.md``: one row per value, best first by validation error."""
    def num(v, spec=".4g"):
        return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) \
            else format(v, spec)

    rows = sorted(payload["runs"].items(), key=lambda kv: kv[1]["best_val_error"])
    lines = [f"# {system.title}: `{payload['predictor']}` over {payload['field']} "
             f"({payload['preset']} preset, seed {payload['seed']})", "",
             "Each value trained with every other setting of the preset; the model is its "
             "epoch with the best validation error; test error as in `hypermpc evaluate`.", "",
             f"| {payload['field']} | best validation error | test error | ± std | median | "
             "status |", "|---|---|---|---|---|---|"]
    for _, r in rows:
        t = r["test"] or {}
        lines.append(f"| {r['value']} | {num(r['best_val_error'])} | "
                     f"{num(t.get('error_mean'))} | {num(t.get('error_std'), '.3g')} | "
                     f"{num(t.get('error_median'), '.3g')} | {training_status(r)} |")
    lines.append("")
    if payload["failed_jobs"]:
        lines += ["Failed jobs:", "", *[f"- `{n}`: {e}" for n, e in
                                        payload["failed_jobs"].items()], ""]
    lines += [f"{len(rows)} runs in {payload['timing']['total_s']:.0f} s on "
              f"{payload['timing']['executor']}. Raw numbers: `sweep.json`.", ""]
    return "\n".join(lines)
