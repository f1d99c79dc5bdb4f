"""``reproduce``, ``study`` and ``sweep``: the commands whose jobs run on the engine's job
pool (this machine's processes or Ray, ``--executor``)."""

from __future__ import annotations

import click

from hypermpc.cli._base import (
    EXIT_JOBS,
    SystemCommand,
    _apply_options,
    _choice,
    _click_option,
    _echo,
    _fail,
    _system_arg,
    _train_params,
    _user_errors,
    _writable_folder,
    main,
)


def _keep_train_gpus(ctx, _param, value):
    ctx.meta["train_gpus"] = value
    return value


def _executor_options(fn):
    """``--workers``, ``--executor``, ``--address``, ``--train-gpus``: where the job pool's
    jobs run (``--train-gpus`` reaches the executor through the click context)."""
    fn = click.option("--train-gpus", type=click.FloatRange(min=0.0), default=0.0,
                      expose_value=False, callback=_keep_train_gpus, show_default=True,
                      help="--executor ray: GPUs each training job asks for (fractions "
                      "share a GPU; JAX in the workers needs a CUDA build to use them).")(fn)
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

    train_gpus = click.get_current_context().meta.get("train_gpus", 0.0)
    if address is not None and name != "ray":
        raise click.UsageError("--address needs --executor ray")
    if train_gpus and name != "ray":
        raise click.UsageError("--train-gpus needs --executor ray")
    return None if name == "process" else make_executor(name, workers=workers,
                                                        address=address,
                                                        train_gpus=train_gpus)


def _pool(workers: int | None, executor: str, address: str | None):
    """The command's job pool: ``--workers`` processes, or the executor asked for."""
    from hypermpc.experiment.jobs import JobPool, default_workers

    return JobPool(workers or default_workers(), _echo,
                   _make_executor(executor, workers, address))


def _fail_jobs(failed: dict | None) -> None:
    """Exit 4 naming the jobs that failed (the others' results are written)."""
    if failed:
        _fail("these jobs failed (results of the others are written): "
              + "; ".join(f"{n}: {e}" for n, e in failed.items()), EXIT_JOBS)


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
                  seeds=seed_list, workers=workers,
                  executor=_make_executor(executor, workers, address),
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
    _fail_jobs(payload.get("failed_jobs"))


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
    with _pool(workers, executor, address) as pool:
        declared.run(sysdef, preset, out, settings, pool=pool, log=_echo)
    click.echo(f"wrote the {name} study to {out}")


@main.command(cls=SystemCommand, system_params=_train_params)
@_system_arg
@click.option("--set", "setting", required=True, metavar="FIELD=V1,V2,...",
              help="The setting to vary and its values, e.g. sigma_robust=0.05,0.2,0.5 (a "
              "field of the predictor, its architecture, or lr, weight_decay, clip, epochs, "
              "history).")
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
                          text, history=preset_def.history)
    out = _writable_folder(out_dir)
    with _pool(workers, executor, address) as pool:
        payload = run(sysdef, predictor, field, values, out, preset_name=preset,
                      data_path=data_path, seed=seed, init_run=init_run, pool=pool,
                      reuse_runs=reuse_runs, log=_echo)
    for name, row in payload["runs"].items():
        test = row["test"]["error_mean"] if row["test"] else float("nan")
        click.echo(f"{name:24s} validation {row['best_val_error']:.4g}, test {test:.4g}")
    _fail_jobs(payload.get("failed_jobs"))




def _improve_params(system) -> list[click.Parameter]:
    return [click.Option(["--preset"], default="quick", show_default=True,
                         type=_choice(system.presets if system else ()),
                         help="Preset of the runs in --run (its windows, split and tasks)."),
            click.Option(["--task"], default=None, type=_choice(
                [t.name for t in system.tasks] if system else ()),
                help="Closed-loop task [default: the system's first].")]


@main.command(cls=SystemCommand, system_params=_improve_params)
@_system_arg
@click.option("--run", "run_dir", required=True, type=click.Path(exists=True, file_okay=False),
              help="A `hypermpc reproduce` output folder: its data and runs/CONTROLLER are "
              "round 0.")
@click.option("--out", "out_dir", required=True, type=click.Path(),
              help="Output folder: improve.json, report.md, round_R/ (logs, data, runs).")
@click.option("--data", "data_dir", type=click.Path(exists=True, file_okay=False),
              default=None, help="The runs' data [default: RUN/data; a --seeds run's seed_S "
              "folder shares its parent's data].")
@click.option("--rounds", type=click.IntRange(min=1), default=3, show_default=True,
              help="Rounds of closed-loop data and fine-tuning.")
@click.option("--controllers", default="hyperpm,const_l,hd_l", show_default=True,
              help="The predictors improved, each on its own closed loop (comma-separated).")
@click.option("--episodes", type=click.IntRange(min=1), default=None,
              help="Closed-loop episodes logged per controller and round [default: the "
              "task's].")
@click.option("--held-out", type=click.IntRange(min=1), default=None,
              help="Held-out episodes each round's runs drive, from the task's own seed "
              "[default: the task's number, so round 0 is reproduce's closed loop].")
@click.option("--epochs", type=click.IntRange(min=1), default=None,
              help="Fine-tuning epochs per round [default: a quarter of the preset's].")
@click.option("--future", type=click.Choice(["applied", "planned"]),  # FutureControls
              default="applied", show_default=True,
              help="The controls the fine-tuning windows' horizon holds: those applied, or "
              "the plans the predictor was given (it then learns what happens to the plans "
              "it is actually given).")
@click.option("--log-weight", type=click.IntRange(min=1), default=1, show_default=True,
              help="Copies of each logged episode in the fine-tuning data (1: every window "
              "counts the same, original or logged).")
@click.option("--lr", type=float, default=None,
              help="The fine-tuning's learning rate [default: the preset's].")
@click.option("--freeze-theta-const", is_flag=True,
              help="Hold each run's θ_const (HyperPM's anchor) at the offline run's values; "
              "only the networks are fine-tuned.")
@click.option("--accept", type=click.Choice(["always", "better"]), default="always",
              show_default=True,
              help="Which fine-tuned runs go on to the next round: every one, or one that "
              "drives the round's training episodes (those the current run just logged) "
              "at a lower mean cost and no lower success; otherwise the current run goes on.")
@click.option("--seeds", default=None, metavar="S1,S2,...",
              help="Improve each training seed of a `reproduce --seeds` folder (--run; its "
              "seed_S runs, its data) with fine-tuning seed S into OUT/seed_S; "
              "OUT/improve.json and OUT/report.md give mean ± std across seeds.")
@_executor_options
@click.pass_context
@_user_errors
def improve(ctx, system, run_dir, out_dir, data_dir, rounds, controllers, episodes, held_out,
            epochs, future, log_weight, lr, freeze_theta_const, accept, seeds, workers,
            executor, address, preset, task):
    """Rounds of learning from the closed loop: log each controller's own episodes, add
    them to the data, fine-tune, evaluate on held-out initial conditions."""
    from pathlib import Path

    from hypermpc.experiment.improve import ImproveSettings
    from hypermpc.experiment.improve import improve as run

    names = tuple(n.strip() for n in controllers.split(",") if n.strip())
    settings = ImproveSettings(rounds=rounds, controllers=names, episodes=episodes,
                               held_out=held_out, epochs=epochs, task=task, future=future,
                               log_weight=log_weight, lr=lr,
                               freeze_theta_const=freeze_theta_const, accept=accept)
    seed_list = _int_list(seeds, "--seeds") if seeds is not None else None
    out = _writable_folder(out_dir)
    with _pool(workers, executor, address) as pool:
        results = run(ctx.meta["system"], Path(run_dir), out, settings, preset_name=preset,
                      pool=pool, log=_echo, data=None if data_dir is None else Path(data_dir),
                      seeds=seed_list)
    for row in results["rounds"]:
        click.echo(f"round {row['round']}: " + ", ".join(
            f"{n} cost {m['cost_mean']['mean'] if seed_list else m['cost_mean']:.4g}"
            for n, m in row["held_out"].items()))
    click.echo(f"wrote {out / 'improve.json'} and {out / 'report.md'}")
    _fail_jobs(results.get("failed_jobs"))
