"""The rope-length study (paper appendix C.5) and, beyond the paper, flying models trained at
one rope length with other lengths: ``hypermpc study drone rope-length``.

For every rope length a dataset is generated and ``const_l``, ``hd_l`` and ``hyperpm`` are
trained and evaluated on it (the paper's figure: prediction error against rope length).
Then the models trained at ``train_length`` track the test references with the plant's rope
set to each length. Everything runs as jobs of the engine's pool.
"""

from __future__ import annotations

import time
from pathlib import Path

from hypermpc._io import atomic_write_json, atomic_write_text
from hypermpc.errors import ConfigError
from hypermpc.evaluation.figures import _save, plt
from hypermpc.experiment import Option, Study
from hypermpc.experiment.jobs import Job
from hypermpc.experiment.pipeline import evaluate_runs
from hypermpc.experiment.reproduction import (
    ControlJob,
    GenerateJob,
    TrainJob,
    control_job,
    generate_job,
    train_job,
)

__all__ = ["rope_length_study", "DEFAULTS", "ROPE_LENGTH_STUDY"]

DEFAULTS = {"lengths": "0.01,0.3,0.6,1.0", "predictors": "const_l,hd_l,hyperpm",
            "train_length": 1.0, "fly_lengths": "0.01,0.5,1.0,1.5"}


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"expected comma-separated numbers, got {text!r}") from None


def _key(length: float) -> str:
    return f"L{length:g}"


def rope_length_study(system, preset_name: str, out: Path, settings: dict, *, pool,
                      log=print) -> dict:
    """Run the study into ``out`` (``study.json``, ``study.md``, figures); returns results."""
    t0 = time.perf_counter()
    preset = system.preset(preset_name)
    lengths, flights = _floats(settings["lengths"]), _floats(settings["fly_lengths"])
    names = [n.strip() for n in str(settings["predictors"]).split(",") if n.strip()]
    train_length = float(settings["train_length"])
    if train_length not in lengths:
        lengths.append(train_length)
    for name in names:
        preset.spec(name)  # an unknown predictor fails before any work
    jobs = []
    for length in lengths:
        data, runs = out / f"data_{_key(length)}", out / _key(length)
        jobs.append(Job(f"data:{length:g}", generate_job,
                        (GenerateJob(system.ref, str(data), preset.n_episodes, seed=0,
                                     options={"rope_length": length}),),
                        cost=0.6 * preset.n_episodes))
        for name in names:
            spec = preset.spec(name)
            init = str(runs / spec.init_from) if spec.init_from else None
            after = [f"data:{length:g}"] + ([f"train:{length:g}:{spec.init_from}"]
                                            if spec.init_from else [])
            jobs.append(Job(f"train:{length:g}:{name}", train_job, (TrainJob(
                system.ref, name, name, str(data), str(runs / name), preset.name, seed=0,
                init_run=init, reuse=True),), after=tuple(after), cost=200.0))
    task = system.task()
    train_runs = out / _key(train_length)
    for fly in flights:
        for name in names:
            jobs.append(Job(f"fly:{fly:g}:{name}", control_job, (ControlJob(
                system.ref, task.name, preset.name, name, str(train_runs / name),
                data=str(out / f"data_{_key(train_length)}"), overrides={"rope_length": fly}),),
                after=(f"train:{train_length:g}:{name}",), cost=100.0))
    log(f"rope-length study: {len(lengths)} lengths × {len(names)} predictors, tracking with "
        f"{len(flights)} plant lengths, on {pool.describe()}")
    outcomes = pool.run(jobs)
    failed = {n: o.error for n, o in outcomes.items() if not o.ok}
    prediction = {}
    for length in lengths:
        runs = [out / _key(length) / n for n in names if outcomes[f"train:{length:g}:{n}"].ok]
        if runs:
            evaluated = evaluate_runs(out / f"data_{_key(length)}", runs)
            prediction[f"{length:g}"] = {n: r["metrics"].error_mean for n, r in evaluated.items()}
    tracking = {f"{fly:g}": {n: outcomes[f"fly:{fly:g}:{n}"].result["summary"]
                             for n in names if outcomes[f"fly:{fly:g}:{n}"].ok}
                for fly in flights}
    results = {"system": system.name, "preset": preset.name, "settings": settings,
               "prediction_error": prediction, "tracking": tracking, "failed_jobs": failed,
               "timing": {"total_s": time.perf_counter() - t0,
                          "jobs_s": {n: o.seconds for n, o in outcomes.items() if o.ok}}}
    figures = _figures(out / "figures", prediction, tracking, names, train_length)
    atomic_write_json(out / "study.json", results)
    atomic_write_text(out / "study.md", _report(results, names, train_length, figures, out))
    return results


def _figures(folder: Path, prediction: dict, tracking: dict, names: list[str],
             train_length: float) -> list[Path]:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name in names:
        xs = [float(k) for k in prediction if name in prediction[k]]
        axes[0].plot(xs, [prediction[f"{x:g}"][name] for x in xs], "o-", label=name)
        ys = [float(k) for k in tracking if name in tracking[k]]
        axes[1].plot(ys, [tracking[f"{y:g}"][name]["cost_mean"] for y in ys], "o-", label=name)
    axes[0].set(xlabel="rope length [m]", ylabel="prediction error (test)", yscale="log",
                title="Models trained and tested at each length")
    axes[1].set(xlabel="plant rope length [m]", ylabel="tracking cost", yscale="log",
                title=f"Models trained at {train_length:g} m")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return [_save(fig, folder / "rope_length.png")]


def _report(results: dict, names: list[str], train_length: float, figures, out: Path) -> str:
    pred, track = results["prediction_error"], results["tracking"]
    lines = [f"# Drone — rope-length study ({results['preset']} preset)", "",
             "Prediction error on each length's own test split (the paper's appendix C.5 "
             "figure; the paper reports that HyperPM's advantage grows with the rope length "
             "and vanishes for a rigid payload):", "",
             "| rope length [m] | " + " | ".join(f"`{n}`" for n in names) + " |",
             "|---|" + "---|" * len(names)]
    for length, row in pred.items():
        lines.append(f"| {length} | " + " | ".join(
            f"{row[n]:.4g}" if n in row else "—" for n in names) + " |")
    lines += ["", f"Tracking with the models trained at {train_length:g} m (cost, success):",
              "", "| plant rope length [m] | " + " | ".join(f"`{n}`" for n in names) + " |",
              "|---|" + "---|" * len(names)]
    for length, row in track.items():
        lines.append(f"| {length} | " + " | ".join(
            f"{row[n]['cost_mean']:.4g}, {100 * row[n]['success_rate']:.0f} %" if n in row
            else "—" for n in names) + " |")
    if results["failed_jobs"]:
        lines += ["", "Failed jobs: " + "; ".join(f"`{n}`: {e}"
                                                  for n, e in results["failed_jobs"].items())]
    lines += ["", *[f"![{Path(p).stem}]({Path(p).relative_to(out)})" for p in figures], "",
              f"Total {results['timing']['total_s']:.0f} s. Raw numbers: `study.json`.", ""]
    return "\n".join(lines)


ROPE_LENGTH_STUDY = Study(
    "rope-length", "prediction against rope length (paper C.5) and tracking with other "
    "lengths than trained", rope_length_study, options=(
        Option("--lengths", "Rope lengths of the datasets, m (comma-separated).", "lengths",
               str),
        Option("--predictors", "Predictors trained at each length.", "predictors", str),
        Option("--train-length", "Length whose models fly the other lengths, m.",
               "train_length", float, 1e-3),
        Option("--fly-lengths", "The plant's rope lengths for tracking, m.", "fly_lengths",
               str)), defaults=DEFAULTS)
"""``hypermpc study drone rope-length``."""
