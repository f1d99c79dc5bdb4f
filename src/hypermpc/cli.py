"""The ``hypermpc`` command line (SPEC §7)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

SYSTEM_NAMES = ("pendulum", "f1tenth")
SIMULATED = ("pendulum",)
"""Systems with a built-in simulator (``generate``)."""


def _progress_factory(desc: str):
    from tqdm.auto import tqdm

    def make(total: int):
        return tqdm(total=total, desc=desc, unit="step", dynamic_ncols=True, leave=True,
                    mininterval=1.0)

    return make


def _fail(message: str) -> None:
    click.echo(f"error: {message}", err=True)
    sys.exit(2)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="hypermpc")
def main() -> None:
    """HyperPM and HyperMPC: learn trajectories of an analytic model's parameters.

    Typical use: generate (or bring) data, train predictors, evaluate them, or reproduce
    a paper experiment with one command.
    """


@main.command()
@click.argument("system", type=click.Choice(SIMULATED))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Folder for episodes.parquet and schema.json.")
@click.option("--episodes", default=360, show_default=True, type=click.IntRange(min=1),
              help="Number of 10 s episodes.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed.")
@click.option("--no-backlash", is_flag=True,
              help="Simulate the pendulum without backlash (sanity-check data).")
@click.option("--bang-bang-episodes", default=0, show_default=True,
              type=click.IntRange(min=0),
              help="This many more episodes with MPC-like bang-bang torques (not in the paper; "
              "the first --episodes are unchanged).")
def generate(system: str, out_dir: str, episodes: int, seed: int, no_backlash: bool,
             bang_bang_episodes: int) -> None:
    """Simulate a dataset for SYSTEM (episodes.parquet + schema.json, the user-data format)."""
    import time

    from hypermpc.systems.registry import get_system

    sysdef = get_system(system)
    t0 = time.perf_counter()
    extra = {"bang_bang_episodes": bang_bang_episodes} if bang_bang_episodes else {}
    path = sysdef.generate(out_dir, episodes, seed, backlash=not no_backlash, **extra)
    click.echo(f"wrote {episodes + bang_bang_episodes} episodes to {path} in "
               f"{time.perf_counter() - t0:.1f} s")


@main.command()
@click.argument("system", type=click.Choice(SYSTEM_NAMES))
@click.option("--model", "predictor", required=True,
              type=click.Choice(["const_s", "const_l", "hd_s", "hd_l", "res", "hyperpm",
                                 "hyperpm_eac"]),
              help="Predictor to train (see the README's table of predictors).")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True),
              help="Dataset folder (with schema.json/.toml) or schema file; for f1tenth "
              "the CSV log (../shared/data/f1tenth/lab_rss1_test.csv).")
@click.option("--out", "run_dir", required=True, type=click.Path(file_okay=False),
              help="Run directory for checkpoints and logs.")
@click.option("--preset", default="quick", show_default=True,
              type=click.Choice(["quick", "paper", "tiny"]), help="Hyper-parameter preset.")
@click.option("--epochs", type=click.IntRange(min=1), default=None,
              help="Override the preset's number of epochs.")
@click.option("--seed", default=0, show_default=True, type=int, help="Training seed.")
@click.option("--init", "init_run", type=click.Path(exists=True, file_okay=False),
              default=None, help="Run directory (normally const_l's) whose θ initialises "
              "this predictor; default: the model's nominal values.")
@click.option("--resume", is_flag=True, help="Continue an interrupted run in --out.")
def train(system, predictor, data_dir, run_dir, preset, epochs, seed, init_run, resume):
    """Train one predictor on a dataset; keeps the epoch with the best validation error."""
    from hypermpc.data import DataError
    from hypermpc.pipeline import train_run
    from hypermpc.training.checkpoint import CheckpointError
    from hypermpc.training.trainer import TrainingDiverged

    try:
        result = train_run(system, predictor, data_dir, run_dir, preset_name=preset,
                           epochs=epochs, seed=seed, init_run=init_run, resume=resume,
                           progress=_progress_factory(predictor))
    except (DataError, CheckpointError) as exc:
        _fail(str(exc))
    except TrainingDiverged as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(3)
    click.echo(f"{predictor}: best validation error {result.best_val_error:.5g} at epoch "
               f"{result.best_epoch}; {result.stopped}; checkpoint in {run_dir}")


@main.command()
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True),
              help="The dataset the runs were trained on.")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(exists=True,
                                                                     file_okay=False))
@click.option("--split", default="test", show_default=True,
              type=click.Choice(["train", "val", "test"]), help="Which split to evaluate.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None,
              help="Also write the prediction section as JSON to this file.")
def evaluate(data_dir, run_dirs, split, json_out):
    """Long-horizon prediction error of trained RUN_DIRS (markdown table)."""
    from hypermpc._io import atomic_write_json
    from hypermpc.data import DataError
    from hypermpc.evaluation.report import prediction_section, prediction_table
    from hypermpc.pipeline import evaluate_runs
    from hypermpc.systems.registry import get_system
    from hypermpc.training.checkpoint import CheckpointError

    try:
        results = evaluate_runs(data_dir, list(run_dirs), split=split)
    except (DataError, CheckpointError, ValueError) as exc:
        _fail(str(exc))
    metrics = {n: r["metrics"] for n, r in results.items()}
    system = get_system(next(iter(results.values()))["config"]["system"])
    click.echo(prediction_table(metrics, reference=system.reference))
    if json_out:
        atomic_write_json(json_out, prediction_section(metrics))


@main.command()
@click.argument("system", type=click.Choice(SYSTEM_NAMES))
@click.option("--preset", default="quick", show_default=True,
              type=click.Choice(["quick", "paper", "tiny"]),
              help="quick: minutes on 2 CPU cores; paper: the paper's settings (hours).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Output folder: results.json, report.md, figures/, runs/ (and data/).")
@click.option("--data", "data_path", type=click.Path(exists=True), default=None,
              help="pendulum: use this dataset instead of generating one; f1tenth: the CSV "
              "log (default: ../shared/data/f1tenth/lab_rss1_test.csv if present).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed.")
@click.option("--reuse-runs", is_flag=True,
              help="Keep predictors already trained to completion in OUT/runs with the same "
              "settings (e.g. after an interruption) instead of training them again.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Training processes (default: min(2, CPU cores)).")
def reproduce(system, preset, out_dir, data_path, seed, reuse_runs, workers):
    """Run a paper experiment end to end and write its report."""
    from hypermpc.data import DataError

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    kwargs = dict(data_path=data_path, seed=seed, progress_factory=_progress_factory,
                  log=lambda m: click.echo(m, err=True), workers=workers,
                  reuse_runs=reuse_runs)
    try:
        if system == "pendulum":
            from hypermpc.systems.pendulum.reproduce import reproduce_pendulum

            payload = reproduce_pendulum(out_dir, preset, **kwargs)
        else:
            from hypermpc.systems.f1tenth.reproduce import reproduce_f1tenth

            payload = reproduce_f1tenth(out_dir, preset, **kwargs)
    except DataError as exc:
        _fail(str(exc))
    pred = payload["prediction"]
    for name, row in pred.items():
        click.echo(f"{name:12s} error {row['error_mean']:.4g} ± {row['error_std']:.3g}")
    click.echo(f"total {payload['timing']['total_s']:.0f} s; report: {Path(out_dir) / 'report.md'}")


@main.command()
@click.argument("system", type=click.Choice(SIMULATED))
@click.option("--model", "run_dir", required=True,
              type=click.Path(exists=True, file_okay=False),
              help="Run directory of a trained pendulum predictor (hypermpc train).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Output folder: control.json and figures.")
@click.option("--episodes", type=click.IntRange(min=1), default=20, show_default=True,
              help="Swing-up episodes.")
@click.option("--seed", default=42, show_default=True, type=int,
              help="Seed of the initial states.")
@click.option("--nodes", type=click.IntRange(min=2), default=350, show_default=True,
              help="MPC shooting nodes (× 0.01 s).")
@click.option("--seconds", type=click.FloatRange(min=0.01), default=10.0, show_default=True,
              help="Episode length.")
@click.option("--oracle", is_flag=True,
              help="Use the run as the oracle's base: its θ with gr = 0 while the simulated "
              "gears are apart (train it on --no-backlash data).")
@click.option("--no-backlash", is_flag=True, help="Control the pendulum without backlash.")
@click.option("--method", type=click.Choice(["rti", "sqp", "ipopt"]), default="rti",
              show_default=True, help="MPC solver.")
@click.option("--terminal-scale", type=click.FloatRange(min=0), default=10.0,
              show_default=True,
              help="Terminal weight = this × Q (the paper: 10; the reference code: 350).")
@click.option("--hard-torque-bound", is_flag=True,
              help="Hard |τ| ≤ 1 at every node (the paper's formulation) instead of the "
                   "default soft bound from node 2 on.")
@click.option("--qp-accept-tol", type=click.FloatRange(min=0), default=1e-6, show_default=True,
              help="Take a QP step HPIPM did not declare converged when its relative KKT "
                   "residual is at most this (0: count every such step as a failure).")
def control(system, run_dir, out_dir, episodes, seed, nodes, seconds, oracle, no_backlash,
            method, terminal_scale, hard_torque_bound, qp_accept_tol):
    """Swing-up with HyperMPC: a trained predictor feeds stage-wise parameters to the MPC."""
    from dataclasses import asdict, replace

    from hypermpc._io import atomic_write_json
    from hypermpc.systems.pendulum.control import QUICK_SWINGUP, episode_record, run_controller
    from hypermpc.systems.pendulum.reproduce import mpc_figures
    from hypermpc.training.checkpoint import CheckpointError, read_config

    try:
        run_config = read_config(run_dir)
    except CheckpointError as exc:
        _fail(str(exc))
    name = "oracle" if oracle else run_config["predictor"]["name"]
    config = replace(QUICK_SWINGUP, n_episodes=episodes, seed=seed, n_nodes=nodes,
                     episode_s=seconds, backlash_deg=None if no_backlash else 15.0,
                     method=method, terminal_scale=terminal_scale,
                     qp_accept_tol=qp_accept_tol,
                     **({"soft_torque": None} if hard_torque_bound else {}))
    try:
        result = run_controller(name, run_dir, config,
                                log=lambda m: click.echo(m, err=True))
    except ValueError as exc:
        _fail(str(exc))
    out = Path(out_dir)
    figures = mpc_figures(out / "figures", {name: result}, config)
    episodes_out = [episode_record(e) for e in result["episodes"]]
    atomic_write_json(out / "control.json", {
        "system": system, "controller": name, "run_dir": str(run_dir),
        "mpc": {name: result["summary"]}, "settings": asdict(config),
        "episodes": episodes_out})
    s = result["summary"]
    click.echo(f"{name}: cost {s['cost_mean']:.2f} ± {s['cost_std']:.2f}, success "
               f"{100 * s['success_rate']:.0f} %, solver failures in "
               f"{100 * s['solver_failure_rate']:.0f} % of episodes "
               f"({100 * s['failed_step_fraction']:.1f} % of steps), solve "
               f"{s['solve_ms_median']:.2f} ms median; wrote {out / 'control.json'} and "
               f"{', '.join(str(p) for p in figures)}")


if __name__ == "__main__":
    main()
