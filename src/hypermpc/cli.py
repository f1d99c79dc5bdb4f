"""The ``hypermpc`` command line (SPEC §7): every choice comes from the system registry.

``SYSTEM`` is a registered system (``hypermpc systems`` lists them) or a reference
``path/to/file.py:NAME`` / ``package.module:NAME`` to a user's system or dynamics model.
The options a system or task declares (``generate`` and ``control``), its predictor names
and its presets are added to the command once ``SYSTEM`` is known, so ``hypermpc train
pendulum --help`` shows them. A user error (bad path, bad data, unknown name, a folder in
use) prints one line and exits with 2; a diverged training exits with 3.
"""

from __future__ import annotations

import functools
import sys
import tempfile
from pathlib import Path

import click

__all__ = ["main"]

EXIT_USAGE, EXIT_DIVERGED, EXIT_JOBS = 2, 3, 4


def _progress_factory(desc: str):
    from tqdm.auto import tqdm

    def make(total: int):
        return tqdm(total=total, desc=desc, unit="step", dynamic_ncols=True, leave=True,
                    mininterval=1.0)

    return make


def _echo(message: str) -> None:
    click.echo(message, err=True)


def _fail(message: str, code: int = EXIT_USAGE):
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def _user_errors(fn):
    """One line and a non-zero exit for every user error instead of a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from hypermpc._io import LockedError
        from hypermpc._refs import ObjectReferenceError
        from hypermpc.data import DataError, DataWarning
        from hypermpc.experiment import ChoiceError
        from hypermpc.experiment.executors import ExecutorUnavailable
        from hypermpc.models import ModelError
        from hypermpc.training.checkpoint import CheckpointError
        from hypermpc.training.trainer import TrainingDiverged

        try:
            return fn(*args, **kwargs)
        except TrainingDiverged as exc:
            _fail(str(exc), EXIT_DIVERGED)
        except (DataError, DataWarning, CheckpointError, LockedError, ChoiceError, ModelError,
                ObjectReferenceError, ExecutorUnavailable, ValueError) as exc:
            _fail(str(exc))
        except MemoryError:
            _fail("out of memory; ask for less (fewer --episodes, a smaller preset)")
        except OSError as exc:
            where = exc.filename or ""
            _fail(f"{where}: {exc.strerror or exc}; check the path and its permissions")

    return wrapper


def _writable_folder(path: str | Path, option: str = "--out") -> Path:
    """Check that ``path`` can be created and written before any long work starts."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise click.UsageError(f"{option} {path}: is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".hypermpc-write-test-"):
            pass
    except OSError as exc:
        raise click.UsageError(f"{option} {path}: cannot write there ({exc.strerror}); "
                               "choose another folder") from None
    return path


def _click_option(option) -> click.Option:
    """A click option from a declared :class:`~hypermpc.experiment.Option`."""
    if option.type is bool:
        return click.Option([option.flag], is_flag=True, default=None, help=option.help)
    if isinstance(option.type, tuple):
        kind = click.Choice(option.type)
    elif option.type in (int, float) and option.minimum is not None:
        kind = (click.IntRange if option.type is int else click.FloatRange)(min=option.minimum)
    else:
        kind = option.type
    return click.Option([option.flag], type=kind, default=None, help=option.help)


def _apply_options(options, settings, values: dict):
    for option in options:
        value = values.pop(option.dest, None)
        if value is not None:
            settings = option.applied(settings, value)
    return settings


class SystemCommand(click.Command):
    """A command whose first argument is ``SYSTEM`` and whose options depend on it."""

    def __init__(self, *args, system_params=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.system_params = system_params or (lambda system: [])

    def _system_token(self, args: list[str]) -> str | None:
        takes_value = {name for p in self.params if isinstance(p, click.Option)
                       and not p.is_flag for name in p.opts}
        skip = False
        for token in args:
            if skip:
                skip = False
            elif token == "--":
                continue
            elif token.startswith("-"):
                skip = token in takes_value
            else:
                return token
        return None

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        from hypermpc.experiment import ChoiceError, get_system

        token = self._system_token(args)
        system = None
        if token is not None:
            try:
                system = get_system(token)
            except ChoiceError as exc:
                if not any(a in ("-h", "--help") for a in args):
                    raise click.UsageError(str(exc), ctx) from None
        ctx.meta["system"] = system
        ctx.meta["system_params"] = self.system_params(system)
        return super().parse_args(ctx, args)

    def get_params(self, ctx: click.Context) -> list[click.Parameter]:
        params = super().get_params(ctx)
        return params[:-1] + ctx.meta.get("system_params", []) + params[-1:]  # --help last


def _system_arg(fn):
    return click.argument("system", metavar="SYSTEM")(fn)


def _choice(values) -> click.ParamType:
    """The choices of a known system; any name before SYSTEM is known (``--help``)."""
    return click.Choice(list(values)) if values else click.STRING


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    click.echo(f"warning: {message}", err=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="hypermpc")
@click.option("--strict", is_flag=True,
              help="Treat implausible values in logs (a value orders of magnitude beyond its "
              "channel's scale) as errors instead of warnings.")
def main(strict: bool) -> None:
    """HyperPM and HyperMPC: learn trajectories of an analytic model's parameters.

    Typical use: generate (or bring) data, train predictors, evaluate them, run one in
    closed loop, or reproduce a paper experiment with one command. `hypermpc systems`
    lists the systems, their presets, predictors and tasks.
    """
    import warnings

    from hypermpc.data import DataWarning

    warnings.showwarning = _show_warning
    if strict:
        warnings.simplefilter("error", DataWarning)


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


def _train_params(system) -> list[click.Parameter]:
    return [
        click.Option(["--model", "predictor"], required=True,
                     type=_choice(system.predictor_names if system else ()),
                     help="Predictor to train (`hypermpc systems` lists each system's)."),
        click.Option(["--preset"], default="quick", show_default=True,
                     type=_choice(system.presets if system else ()),
                     help="Hyper-parameter preset.")]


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
@click.pass_context
@_user_errors
def train(ctx, system, data_dir, run_dir, epochs, seed, init_run, resume, overwrite,
          predictor, preset):
    """Train one predictor on a dataset; keeps the epoch with the best validation error."""
    from hypermpc.experiment.pipeline import train_run

    if resume and overwrite:
        raise click.UsageError("--resume and --overwrite exclude each other")
    out = _writable_folder(run_dir)
    outcome = train_run(ctx.meta["system"], predictor, data_dir, out, preset_name=preset,
                        epochs=epochs, seed=seed, init_run=init_run, resume=resume,
                        overwrite=overwrite, progress=_progress_factory(predictor))
    click.echo(f"{predictor}: best validation error {outcome.best_val_error:.5g} at epoch "
               f"{outcome.best_epoch}; {outcome.result.description}; checkpoint in {out}")
    if outcome.status != "completed":
        sys.exit(EXIT_USAGE)


@main.command()
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True),
              help="The data the runs were trained on.")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(exists=True,
                                                                     file_okay=False))
@click.option("--split", default="test", show_default=True,
              type=click.Choice(["train", "val", "test"]), help="Which split to evaluate.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None,
              help="Also write the prediction section as JSON to this file.")
@click.option("--allow-other-data", is_flag=True,
              help="Evaluate even when --data is not the data the runs were trained on.")
@_user_errors
def evaluate(data_dir, run_dirs, split, json_out, allow_other_data):
    """Long-horizon prediction error of trained RUN_DIRS (markdown table)."""
    import warnings

    from hypermpc._io import atomic_write_json
    from hypermpc.evaluation.report import prediction_section, prediction_table
    from hypermpc.experiment import system_of
    from hypermpc.experiment.pipeline import evaluate_runs

    if json_out:
        _writable_folder(Path(json_out).resolve().parent, "--json")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = evaluate_runs(data_dir, list(run_dirs), split=split,
                                allow_other_data=allow_other_data)
    for w in caught:
        _echo(f"warning: {w.message}")
    metrics = {n: r["metrics"] for n, r in results.items()}
    system = system_of(next(iter(results.values()))["config"])
    click.echo(prediction_table(metrics, reference=system.reference))
    if json_out:
        atomic_write_json(json_out, prediction_section(metrics))


def _executor_options(fn):
    """``--workers``, ``--executor``, ``--address``: where the job pool's jobs run."""
    fn = click.option("--address", default=None, metavar="ADDR",
                      help="--executor ray: a running Ray cluster ('auto', HOST:6379 or "
                      "ray://HOST:10001; default: start a local instance).")(fn)
    fn = click.option("--executor", type=click.Choice(["process", "ray"]), default="process",
                      show_default=True, help="Run the jobs in this machine's processes or as "
                      "Ray tasks (pip install \"hypermpc[ray]\"; outputs on storage every "
                      "node sees at the same path).")(fn)
    return click.option("--workers", type=click.IntRange(min=1), default=None,
                        help="Processes of the job pool (default: min(2, CPU cores)); with "
                        "--executor ray and no --address: the CPUs of the local Ray "
                        "instance.")(fn)


def _make_executor(name: str, workers: int | None, address: str | None):
    """The Ray executor, or None for this machine's processes (``--workers`` of them)."""
    from hypermpc.experiment.executors import make_executor

    if address is not None and name != "ray":
        raise click.UsageError("--address needs --executor ray")
    return None if name == "process" else make_executor(name, workers=workers,
                                                        address=address)


def _int_list(text: str, option: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise click.UsageError(f"{option} {text}: expected comma-separated integers, e.g. "
                               "0,1,2") from None
    if not values:
        raise click.UsageError(f"{option}: give at least one seed, e.g. 0,1,2")
    return values


def _reproduce_params(system) -> list[click.Parameter]:
    return [click.Option(["--preset"], required=True,
                         type=_choice(system.presets if system else ()),
                         help="quick: minutes on 2 CPU cores; paper: the paper's settings "
                         "(hours).")]


@main.command(cls=SystemCommand, system_params=_reproduce_params)
@_system_arg
@click.option("--out", "out_dir", required=True, type=click.Path(),
              help="Output folder: results.json, report.md, figures/, runs/ (and data/).")
@click.option("--data", "data_path", type=click.Path(exists=True), default=None,
              help="A simulated system: use this dataset instead of generating one; a system "
              "of logs: its data (default: the system's, `hypermpc systems` says which).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed.")
@click.option("--reuse-runs", is_flag=True,
              help="Keep the runs in OUT/runs that completed with the same configuration and "
              "data (e.g. after an interruption); train the others again.")
@click.option("--overwrite", is_flag=True, help="Train everything again in an OUT that holds "
              "an experiment.")
@_executor_options
@click.option("--seeds", default=None, metavar="S1,S2,...",
              help="Train every predictor and run every controller once per seed (OUT/seed_S/), "
              "on the data of --seed; OUT/report.md gives mean ± std across seeds.")
@click.pass_context
@_user_errors
def reproduce(ctx, system, out_dir, data_path, seed, reuse_runs, overwrite, workers, executor,
              address, seeds, preset):
    """Run a paper experiment end to end and write its report."""
    from hypermpc.experiment import reproduce as run

    seed_list = _int_list(seeds, "--seeds") if seeds is not None else None
    out = _writable_folder(out_dir)
    payload = run(ctx.meta["system"], preset, out, data_path=data_path, seed=seed,
                  seeds=seed_list, executor=_make_executor(executor, workers, address),
                  reuse_runs=reuse_runs, overwrite=overwrite, log=_echo)
    if seed_list is None:
        for name, row in payload["prediction"].items():
            click.echo(f"{name:12s} error {row['error_mean']:.4g} ± {row['error_std']:.3g}")
        for name, row in payload.get("mpc", {}).items():
            click.echo(f"{name:12s} success {100 * row['success_rate']:.0f} %, cost "
                       f"{row['cost_mean']:.2f}")
    else:
        for name, row in payload["prediction"].items():
            e = row["error_mean"]
            click.echo(f"{name:12s} error {e['mean']:.4g} ± {e['std']:.3g} across "
                       f"{e['n']} seeds")
    click.echo(f"total {payload['timing']['total_s']:.0f} s; report: {out / 'report.md'}")
    if payload.get("failed_jobs"):
        _fail("these jobs failed (results of the others are written): "
              + "; ".join(f"{n}: {e}" for n, e in payload["failed_jobs"].items()), EXIT_JOBS)


def _study_params(system) -> list[click.Parameter]:
    options = {o.flag: o for st in (system.studies if system else ()) for o in st.options}
    return [click.Option(["--preset"], default="quick", show_default=True,
                         type=_choice(system.presets if system else ()),
                         help="Preset of the runs the study trains."),
            *(_click_option(o) for o in options.values())]


@main.command(cls=SystemCommand, system_params=_study_params)
@_system_arg
@click.argument("name", metavar="STUDY")
@click.option("--out", "out_dir", required=True, type=click.Path(),
              help="Output folder of the study (its data, runs, results and report).")
@_executor_options
@click.pass_context
@_user_errors
def study(ctx, system, name, out_dir, workers, executor, address, preset, **extra):
    """Run one of SYSTEM's studies beyond the paper's tables (`hypermpc systems` lists them)."""
    sysdef = ctx.meta["system"]
    declared = sysdef.study(name)
    settings = _apply_options(declared.options, dict(declared.defaults), extra)
    out = _writable_folder(out_dir)
    from hypermpc.experiment.jobs import JobPool, default_workers

    with JobPool(workers or default_workers(), _echo,
                 _make_executor(executor, workers, address)) as pool:
        declared.run(sysdef, preset, out, settings, pool=pool, log=_echo)
    click.echo(f"wrote the {name} study to {out}")


@main.command(cls=SystemCommand, system_params=_train_params)
@_system_arg
@click.option("--set", "setting", required=True, metavar="FIELD=V1,V2,...",
              help="The setting to vary and its values, e.g. sigma_robust=0.05,0.2,0.5 (a "
              "field of the predictor, its architecture, or lr, weight_decay, clip, epochs).")
@click.option("--out", "out_dir", required=True, type=click.Path(),
              help="Output folder: sweep.json, sweep.md, runs/ (and data/).")
@click.option("--data", "data_path", type=click.Path(exists=True), default=None,
              help="The data (default as for reproduce: generated for a simulated system, "
              "the system's own logs otherwise).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed.")
@click.option("--init", "init_run", type=click.Path(exists=True, file_okay=False),
              default=None, help="A trained run whose θ initialises every run (default: the "
              "predictor's init_from predictor is trained first).")
@click.option("--reuse-runs", is_flag=True,
              help="Keep the runs in OUT/runs that completed with the same configuration.")
@_executor_options
@click.pass_context
@_user_errors
def sweep(ctx, system, setting, out_dir, data_path, seed, init_run, reuse_runs, workers,
          executor, address, predictor, preset):
    """Train one predictor once per value of one setting and compare the runs."""
    from hypermpc.experiment.jobs import JobPool, default_workers
    from hypermpc.experiment.sweep import parse_values
    from hypermpc.experiment.sweep import sweep as run

    sysdef = ctx.meta["system"]
    field, sep, text = setting.partition("=")
    if not sep or not field.strip():
        raise click.UsageError(f"--set {setting}: expected FIELD=V1,V2,..., e.g. "
                               "sigma_robust=0.05,0.2,0.5")
    field = field.strip()
    preset_def = sysdef.preset(preset)
    values = parse_values(preset_def.spec(predictor), preset_def.train_config(predictor), field,
                          text)
    out = _writable_folder(out_dir)
    with JobPool(workers or default_workers(), _echo,
                 _make_executor(executor, workers, address)) as pool:
        payload = run(sysdef, predictor, field, values, out, preset_name=preset,
                      data_path=data_path, seed=seed, init_run=init_run, pool=pool,
                      reuse_runs=reuse_runs, log=_echo)
    for name, row in payload["runs"].items():
        test = row["test"]["error_mean"] if row["test"] else float("nan")
        click.echo(f"{name:24s} validation {row['best_val_error']:.4g}, test {test:.4g}")
    if payload["failed_jobs"]:
        _fail("these jobs failed (results of the others are written): "
              + "; ".join(f"{n}: {e}" for n, e in payload["failed_jobs"].items()), EXIT_JOBS)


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
@click.pass_context
@_user_errors
def control(ctx, system, run_dir, out_dir, episodes, seed, oracle, data_path, force, overwrite,
            task, preset, **extra):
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
                         overwrite=overwrite, data_path=data_path, log=_echo)
    s = report["mpc"][report["controller"]]
    click.echo(f"{report['controller']}: cost {s['cost_mean']:.2f} ± {s['cost_std']:.2f}, "
               f"success {100 * s['success_rate']:.0f} %, solver failures in "
               f"{100 * s['solver_failure_rate']:.0f} % of episodes "
               f"({100 * s['failed_step_fraction']:.1f} % of steps), solve "
               f"{s['solve_ms_median']:.2f} ms median; wrote {out / 'control.json'} and "
               f"{', '.join(report['figures'])}")

if __name__ == "__main__":
    main()
