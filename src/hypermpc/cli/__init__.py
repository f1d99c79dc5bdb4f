"""The ``hypermpc`` command line: every choice comes from the system registry.

``SYSTEM`` is a registered system (``hypermpc systems`` lists them) or a reference
``path/to/file.py:NAME`` / ``package.module:NAME`` to a user's system or dynamics model.
The options a system or task declares (``generate`` and ``control``), its predictor names
and its presets are added to the command once ``SYSTEM`` is known, so ``hypermpc train
pendulum --help`` shows them. A user error (:class:`~hypermpc.errors.UserError`: bad path,
bad data, unknown name or setting, a folder in use) prints one line and exits with 2; a
diverged training exits with 3. Any other exception is a bug in hypermpc: it keeps its
traceback, which ends with a line saying where to report it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from hypermpc.cli import _jobs  # noqa: F401 - registers reproduce, study, sweep
from hypermpc.cli._base import (
    EXIT_USAGE,
    SystemCommand,
    _apply_options,
    _choice,
    _click_option,
    _echo,
    _progress_factory,
    _system_arg,
    _train_params,
    _user_errors,
    _writable_folder,
    main,
)

__all__ = ["main"]


@main.command()
def systems() -> None:
    """List the systems with their presets, predictors and closed-loop tasks."""
    from hypermpc.experiment import get_system, system_names

    for name in system_names():
        s = get_system(name)
        kind = "simulated" if s.data.generate else f"data: {s.data.help}"
        click.echo(f"{name} ({s.model.name}, {kind}): presets {', '.join(s.presets)}; "
                   f"predictors {', '.join(s.predictor_names)}"
                   + "".join(f"; task {t.name}: {', '.join(t.controllers)}" for t in s.tasks)
                   + "".join(f"; study {st.name}: {st.help}" for st in s.studies))


def _generate_params(system) -> list[click.Parameter]:
    return [_click_option(o) for o in (system.data.options if system else ())]


@main.command(cls=SystemCommand, system_params=_generate_params)
@_system_arg
@click.option("--out", "out_dir", required=True, type=click.Path(),
              help="Folder for episodes.parquet and schema.json.")
@click.option("--episodes", type=click.IntRange(min=1), default=None,
              help="Number of episodes [default: the quick preset's].")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed.")
@click.option("--overwrite", is_flag=True, help="Replace a dataset already in --out.")
@click.pass_context
@_user_errors
def generate(ctx, system: str, out_dir: str, episodes: int | None, seed: int,
             overwrite: bool, **extra) -> None:
    """Simulate a dataset for SYSTEM (episodes.parquet + schema.json, the user-data format)."""
    import time

    from hypermpc.data.folder import generated_dataset

    sysdef = ctx.meta["system"]
    if sysdef.data.generate is None:
        raise click.UsageError(f"system {sysdef.name!r} has no simulator; bring logs "
                               f"({sysdef.data.help})")
    options = _apply_options(sysdef.data.options, {}, extra)
    n = episodes or sysdef.preset("quick").n_episodes
    out = _writable_folder(out_dir)
    t0 = time.perf_counter()
    path, _ = generated_dataset(out, sysdef.data.generate, n, seed, options,
                                overwrite=overwrite, reuse=False)
    total = n + options.get("bang_bang_episodes", 0)
    click.echo(f"wrote {total} episodes to {path} in {time.perf_counter() - t0:.1f} s")


@main.command(cls=SystemCommand, system_params=_train_params)
@_system_arg
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True),
              help="Dataset folder (with schema.json/.toml), schema file, or the system's "
              "log file (`hypermpc systems` says which).")
@click.option("--out", "run_dir", required=True, type=click.Path(),
              help="Run directory for checkpoints and logs.")
@click.option("--epochs", type=click.IntRange(min=1), default=None,
              help="Override the preset's number of epochs.")
@click.option("--seed", default=0, show_default=True, type=int, help="Training seed.")
@click.option("--init", "init_run", type=click.Path(exists=True, file_okay=False),
              default=None, help="Run directory (normally const_l's) whose θ initialises "
              "this predictor; default: the model's nominal values.")
@click.option("--resume", is_flag=True, help="Continue the run in --out (same settings; more "
              "--epochs allowed).")
@click.option("--overwrite", is_flag=True, help="Replace a run already in --out.")
@click.option("--split", "split_file", type=click.Path(exists=True, dir_okay=False),
              default=None, help='The episodes of each split as JSON {"train": [ids], "val": '
              '[ids], "test": [ids]} (default: 70/20/10 %% by episode, seed 42, or the '
              "system's fixed split).")
@click.option("--weights-from", "weights_from", type=click.Path(exists=True, file_okay=False),
              default=None, help="A trained run of the same predictor to fine-tune: its "
              "weights, θ and input normalisation are the start (e.g. on data that adds "
              "closed-loop episodes, `control --log-data`).")
@click.pass_context
@_user_errors
def train(ctx, system, data_dir, run_dir, epochs, seed, init_run, resume, overwrite,
          split_file, weights_from, predictor, preset):
    """Train one predictor on a dataset; keeps the epoch with the best validation error."""
    from hypermpc.experiment.pipeline import train_run

    if resume and overwrite:
        raise click.UsageError("--resume and --overwrite exclude each other")
    out = _writable_folder(run_dir)
    outcome = train_run(ctx.meta["system"], predictor, data_dir, out, preset_name=preset,
                        epochs=epochs, seed=seed, init_run=init_run, resume=resume,
                        overwrite=overwrite, progress=_progress_factory(predictor),
                        split_file=split_file, weights_from=weights_from)
    click.echo(f"{predictor}: best validation error {outcome.best_val_error:.5g} at epoch "
               f"{outcome.best_epoch}; {outcome.result.description}; checkpoint in {out}")
    if outcome.status != "completed":
        sys.exit(EXIT_USAGE)


@main.command()
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True),
              help="The data the runs were trained on.")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(exists=True,
                                                                     file_okay=False))
@click.option("--split", default="test", show_default=True, metavar="test|val|train|all|FILE",
              help="Which split to evaluate; all: every episode of --data, for held-out "
              "data (e.g. generated with another seed); FILE: the test episodes of a split "
              'file {"train": [...], "val": [...], "test": [ids]}.')
@click.option("--reference", default=None, metavar="NAME",
              help="The run improvements are measured against [default: the system's "
              "reference predictor if given, else the first constant model].")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None,
              help="Also write the prediction section as JSON to this file.")
@click.option("--allow-other-data", is_flag=True,
              help="Evaluate even when --data is not the data the runs were trained on.")
@_user_errors
def evaluate(data_dir, run_dirs, split, reference, json_out, allow_other_data):
    """Long-horizon prediction error of trained RUN_DIRS (markdown table)."""
    import warnings

    from hypermpc._io import atomic_write_json
    from hypermpc.evaluation.report import prediction_section, prediction_table
    from hypermpc.experiment.pipeline import evaluate_runs

    split_file = None
    if split not in ("train", "val", "test", "all"):
        if not Path(split).is_file():
            raise click.BadParameter(f"{split!r} is neither test, val, train, all nor a split "
                                     "file", param_hint="--split")
        split_file, split = split, "test"
    if json_out:
        _writable_folder(Path(json_out).resolve().parent, "--json")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = evaluate_runs(data_dir, list(run_dirs), split=split,
                                allow_other_data=allow_other_data, split_file=split_file,
                                reference=reference)
    for w in caught:
        _echo(f"warning: {w.message}")
    metrics = {n: r["metrics"] for n, r in results.items()}
    references = [n for n, r in results.items() if r["is_reference"]]
    click.echo(prediction_table(metrics, reference=references[0] if references else "—"))
    if json_out:
        atomic_write_json(json_out, prediction_section(metrics))


def _control_params(system) -> list[click.Parameter]:
    tasks = system.tasks if system else ()
    options = {o.flag: o for t in tasks for o in t.options}
    return [click.Option(["--task"], type=_choice([t.name for t in tasks]),
                         default=None, help="Closed-loop task [default: the system's first]."),
            click.Option(["--preset"], default="quick", show_default=True,
                         type=_choice(system.presets if system else ()),
                         help="Preset whose task settings are the defaults."),
            *(_click_option(o) for o in options.values())]


@main.command(cls=SystemCommand, system_params=_control_params)
@_system_arg
@click.option("--model", "run_dir", required=True,
              type=click.Path(exists=True, file_okay=False),
              help="Run directory of a trained predictor of SYSTEM (hypermpc train).")
@click.option("--out", "out_dir", required=True, type=click.Path(),
              help="Output folder: control.json and figures.")
@click.option("--episodes", type=click.IntRange(min=1), default=None,
              help="Episodes [default: the preset's].")
@click.option("--seed", type=int, default=None, help="Seed of the initial conditions "
              "[default: the preset's].")
@click.option("--oracle", "oracle", is_flag=False, flag_value="oracle", default=None,
              help="Run the task's oracle (default name: oracle) on the run's θ_const.")
@click.option("--data", "data_path", type=click.Path(exists=True), default=None,
              help="For a task whose episodes come from data (tracking): the data [default: "
              "the data the run was trained on].")
@click.option("--force", is_flag=True, help="Control with a run that diverged or never "
              "improved on its initial weights.")
@click.option("--overwrite", is_flag=True, help="Replace a control.json already in --out.")
@click.option("--log-data", is_flag=True, help="Also write the episodes as a dataset in "
              "OUT/data (states, applied controls, hidden signals, and the planned controls "
              "the predictor was given), to train on.")
@click.pass_context
@_user_errors
def control(ctx, system, run_dir, out_dir, episodes, seed, oracle, data_path, force, overwrite,
            log_data, task, preset, **extra):
    """Closed loop with HyperMPC: a trained predictor feeds stage-wise θ to the MPC."""
    from dataclasses import replace

    from hypermpc.experiment.control import run_control

    sysdef = ctx.meta["system"]
    decl = sysdef.task(task)
    settings = _apply_options(decl.options, decl.settings_for(preset), extra)
    if episodes is not None:
        settings = replace(settings, n_episodes=episodes)
    if seed is not None:
        settings = replace(settings, seed=seed)
    out = _writable_folder(out_dir)
    report = run_control(sysdef, decl, settings, run_dir, out, oracle=oracle, force=force,
                         overwrite=overwrite, data_path=data_path, log_data=log_data, log=_echo)
    s = report["mpc"][report["controller"]]
    click.echo(f"{report['controller']}: cost {s['cost_mean']:.2f} ± {s['cost_std']:.2f}, "
               f"success {100 * s['success_rate']:.0f} %, solver failures in "
               f"{100 * s['solver_failure_rate']:.0f} % of episodes "
               f"({100 * s['failed_step_fraction']:.1f} % of steps), solve "
               f"{s['solve_ms_median']:.2f} ms median (p95 {s['solve_ms_p95']:.2f}), "
               f"{100 * s['over_period_step_fraction']:.1f} % of steps over the control "
               f"period; wrote {out / 'control.json'}"
               + (f", the episodes as a dataset in {out / report['data']}"
                  if "data" in report else "")
               + f" and {', '.join(report['figures'])}")

if __name__ == "__main__":
    main()
