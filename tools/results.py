"""The committed results and the tables rendered from them.

Every measured number in README.md, docs/ and benchmarks/README.md comes from a committed
results file: ``results/<system>-quick.json`` (a ``reproduce <system> --preset quick``
run's ``results.json`` with where it came from) and ``benchmarks/results.json`` (the
output of ``benchmarks/run.py --json``). The markdown holds marked blocks::

    <!-- render: pendulum.prediction -->
    ...generated, do not edit...
    <!-- /render -->

and this script rewrites each block from the files. ``tests/test_docs.py`` fails when a
committed block differs from what the results give.

Usage (from the repository root)::

    python tools/results.py record pendulum runs/quick --wall-s 1300 --command "..."
    python tools/results.py render            # rewrite the blocks
    python tools/results.py render --check    # exit 1 and list the stale blocks
"""

from __future__ import annotations

import argparse
import datetime
import json
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = ("README.md", "docs/pendulum.md", "docs/drone.md", "docs/f1tenth.md",
             "docs/racing.md", "docs/user-guide.md", "benchmarks/README.md")
BLOCK = re.compile(r"(<!-- render: (?P<name>[\w.-]+) -->\n)(?P<body>.*?)(<!-- /render -->)",
                   re.S)
SYSTEMS = ("pendulum", "drone", "f1tenth", "racing")


class RenderError(RuntimeError):
    """A block names a table that does not exist, or its results file is missing."""


# --- the results files --------------------------------------------------------------------

def results_path(root: Path, system: str, seeds: bool = False, study: str = "") -> Path:
    """``results/<system>[-<study>]-quick[-seeds].json``: a study is a quick run of another
    configuration kept beside the defaults' (e.g. a setting the defaults left off)."""
    return root / "results" / f"{system}{f'-{study}' if study else ''}-quick" \
        f"{'-seeds' if seeds else ''}.json"


def load_results(root: Path, system: str) -> dict:
    path = results_path(root, system)
    if not path.exists():
        raise RenderError(f"{path} is missing: run `hypermpc reproduce {system} --preset quick "
                          f"--out DIR` and `python tools/results.py record {system} DIR`")
    return json.loads(path.read_text())


def _git(root: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                          check=True).stdout.strip()


def record(root: Path, system: str, run_dir: Path, wall_s: float | None, command: str,
           checkout: Path | None = None, seeds: bool = False, study: str = "") -> Path:
    """Copy ``run_dir/results.json`` to ``root/results/<system>-quick.json`` with its
    provenance: the commit of ``checkout`` (the clone the run was made from; default
    ``root``), whether it had local changes, the command and its wall time (installation
    included, if given)."""
    checkout = root if checkout is None else checkout
    payload = json.loads((run_dir / "results.json").read_text())
    if payload.get("system") != system or payload.get("preset") != "quick":
        raise RenderError(f"{run_dir}/results.json is a {payload.get('preset')} run of "
                          f"{payload.get('system')}, not a quick run of {system}")
    if seeds != ("seeds" in payload):
        raise RenderError(f"{run_dir}/results.json is {'not ' if seeds else ''}a --seeds run; "
                          f"{'drop' if not seeds else 'pass'} --seeds")
    for key in [k for k in payload if k.endswith("_episodes")]:
        payload.pop(key)  # per-episode records: in the run folder, not needed for the tables
    payload["provenance"] = {
        "commit": _git(checkout, "rev-parse", "HEAD"),
        "local_changes": bool(_git(checkout, "status", "--porcelain", "--untracked-files=no")),
        "recorded": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d"),
        "command": command, "wall_s": wall_s}
    out = results_path(root, system, seeds, study)
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(payload, indent=1, sort_keys=False) + "\n")
    return out


# --- tables -------------------------------------------------------------------------------

def _f(value, spec: str = ".4g") -> str:
    return "—" if value is None else format(value, spec)


def _pct(value) -> str:
    return "—" if value is None else f"{100 * value:.0f} %"


def _system(name: str):
    from hypermpc.experiment import get_system
    return get_system(name)


def _prediction(system_name: str, root: Path) -> str:
    system, results = _system(system_name), load_results(root, system_name)
    reference = system.reference
    lines = ["| model | error (ours) | median | improvement vs `" + reference + "` | "
             "error (paper) | improvement (paper) |", "|---|---|---|---|---|---|"]
    for name, m in results["prediction"].items():
        paper = system.paper.get(name, {})
        best = " **" if name == "hyperpm" else " "
        lines.append(f"| `{name}` |{best}{m['error_mean']:.4g} ± {m['error_std']:.3g}"
                     f"{'**' if name == 'hyperpm' else ''} | {_f(m.get('error_median'), '.3g')}"
                     f" | {_f(m['improvement_pct'], '.1f')} % | {_f(paper.get('error'))} | "
                     + (f"{paper['improvement']:.1f} %" if paper.get("improvement") is not None
                        else "—") + " |")
    first = next(iter(results["prediction"].values()))
    return "\n".join(lines) + (f"\n\n{first['n_windows']} test windows; mean ± std over "
                               "windows.")


def _drone_prediction(root: Path) -> str:
    results = load_results(root, "drone")
    by_base, pred = results["prediction_by_base"], results["prediction"]
    lines = ["| base model | model | error (ours) | median | improvement vs the base's "
             "`const_l` | error (paper) | improvement (paper) |",
             "|---|---|---|---|---|---|---|"]
    for name, r in by_base.items():
        base = "nominal" if r["base"] == "const_l" else "residual"
        paper_imp = r["paper_improvement_pct"]
        improvement = "—" if r["base"] == name else f"{r['improvement_pct']:.1f} %"
        paper_text = "—" if paper_imp is None or r["base"] == name else f"{paper_imp:.1f} %"
        lines.append(f"| {base} | `{name}` | {r['error']:.4g} ± "
                     f"{pred[name]['error_std']:.3g} | {_f(pred[name].get('error_median'), '.3g')}"
                     f" | {improvement} | {_f(r['paper_error'])} | {paper_text} |")
    first = next(iter(pred.values()))
    return "\n".join(lines) + (f"\n\n{first['n_windows']} test windows; the residual model's "
                               "`const_l` is `res`.")


def _swingup(root: Path) -> str:
    system, results = _system("pendulum"), load_results(root, "pendulum")
    task = system.task("swingup")
    mpc = results["mpc"]
    lines = ["| controller | cost | success | episodes with a failed solve | paper: cost, "
             "success, failures |", "|---|---|---|---|---|"]
    for name, m in mpc.items():
        p = task.paper.get(name)
        paper = "—" if not p else f"{p['cost']}, {_pct(p['success'])}, {_pct(p['failures'])}"
        lines.append(f"| `{name}` | {m['cost_mean']:.2f} ± {m['cost_std']:.2f} | "
                     f"{_pct(m['success_rate'])} | {_pct(m['solver_failure_rate'])} | {paper} |")
    settings = results["mpc_settings"]
    n = next(iter(mpc.values()))["n_episodes"]
    return "\n".join(lines) + (f"\n\n{n} episodes of {settings['episode_s']:g} s from the same "
                               f"initial states for every controller; N = "
                               f"{settings['n_nodes']} stage-wise parameters.")


def _tracking(root: Path) -> str:
    results = load_results(root, "drone")
    mpc, rel = results["mpc"], results.get("tracking_relative", {})
    lines = ["| controller | cost | cost / `const_l`'s | position RMSE (median) [m] | "
             "episodes with a failed solve |", "|---|---|---|---|---|"]
    for name, m in mpc.items():
        r = rel.get(name, {})
        lines.append(f"| `{name}` | {m['cost_mean']:.0f} ± {m['cost_std']:.0f} | "
                     f"{_f(r.get('cost_relative_to_const_l'), '.3f')} | "
                     f"{_f(r.get('position_rmse_median'), '.3f')} | "
                     f"{_pct(m['solver_failure_rate'])} |")
    n = next(iter(mpc.values()))["n_episodes"]
    return "\n".join(lines) + (f"\n\n{n} recorded test paths; the paper's figure has "
                               "`hyperpm` at about 0.91 of `const_l`'s cost.")


def _race(root: Path) -> str:
    results = load_results(root, "racing")
    mpc, settings = results["mpc"], results["mpc_settings"]
    paper_times = _system("racing").task("race").paper
    lines = ["| controller | total cost ℓ | safety ℓ_s | progress [m] | lap time [s] | "
             "track exits | left the track [% episodes] | episodes with a failed solve | "
             "solve / inference [ms] | paper: solve / inference [ms] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, m in mpc.items():
        times = paper_times.get(name, {})
        solve, inference = times.get("solve_ms"), times.get("inference_ms")
        paper = "—" if solve is None else f"{solve} / {inference if inference else '—'}"
        lines.append(
            f"| `{name}` | {m['cost_mean']:.1f} ± {m['cost_std']:.1f} | "
            f"{m['safety_mean']:.1f} | {m['progress_mean']:.1f} | {_f(m['lap_time_mean'], '.2f')}"
            f" | {m['track_exits_mean']:.1f} | {_pct(1 - m['success_rate'])} | "
            f"{_pct(m['solver_failure_rate'])} | {m['solve_ms_median']:.2f} / "
            f"{m['inference_ms_median']:.2f} | {paper} |")
    n = next(iter(mpc.values()))["n_episodes"]
    return "\n".join(lines) + (
        f"\n\n{n} episodes of {settings['episode_s']:g} s per controller, the same starts for "
        f"every controller, on {', '.join(f'`{t}`' for t in settings['tracks'])} in turn; "
        f"N = {settings['n_nodes']} over {settings['horizon_s']:g} s. Means over the "
        "episodes; the lap time is the mean of each episode's fastest 80 % of full laps; "
        "track exits per episode. Our times are medians on this machine, the paper's means "
        "on a laptop CPU (another machine and OCP).")


def _race_prediction(root: Path) -> str:
    """Each controller's plans 0.84 s ahead against what followed in the race, beside the
    predictor's error on the driver's test split."""
    results = load_results(root, "racing")
    mpc, test = results["mpc"], results["prediction"]
    states = (("n", "n [m]"), ("mu", "μ [rad]"), ("v_x", "v_x [m/s]"), ("v_y", "v_y [m/s]"),
              ("r", "r [rad/s]"))
    lines = ["| controller | test-split error | " + " | ".join(label for _, label in states)
             + " |", "|---|---|" + "---|" * len(states)]
    for name, m in mpc.items():
        error = test.get(name, {}).get("error_mean")
        lines.append(f"| `{name}` | {_f(error)} | " + " | ".join(
            _f(m.get(f"predicted_{key}_rmse_mean"), ".3f") for key, _ in states) + " |")
    return "\n".join(lines) + (
        "\n\nRMS over every step of the race of the error between what each step's plan "
        "predicted 0.84 s (28 periods) ahead and the state measured then, mean over the "
        "episodes; the test-split error is the prediction table's (the driver's data).")


def _section(system_name: str, key: str, root: Path) -> str:
    """A system's own report section (its declaration renders it), from the results."""
    system, results = _system(system_name), load_results(root, system_name)
    if key not in results:
        raise RenderError(f"results/{system_name}-quick.json has no {key!r} section: record a "
                          "run of a version that writes it")
    section = next(x for x in system.sections if x.key == key)
    return "\n".join(section.render(results[key], results))


def _sweep_over_seeds(name: str, root: Path) -> str:
    """``results/<name>/seed_*/sweep.json`` (one ``hypermpc sweep`` per training seed): the
    validation and test error of each value, mean ± std across the seeds, and the R² of
    each anticipation group where the sweep scored one."""
    import numpy as np

    files = sorted((root / "results" / name).glob("seed_*/sweep.json"))
    if not files:
        raise RenderError(f"results/{name}/seed_*/sweep.json are missing")
    sweeps = [json.loads(f.read_text()) for f in files]
    field = sweeps[0]["field"]
    runs = [f"{field}={v:g}" if isinstance(v, float) else f"{field}={v}"
            for v in sweeps[0]["values"]]
    scored = [r for s in sweeps for r in s["runs"].values() if "anticipation" in r["test"]]
    groups = [k[3:] for k in scored[0]["test"]["anticipation"]
              if k.startswith("r2_") and not k.endswith("_by_step")] if scored else []
    lines = [f"| `{field}` | validation error | test error | test windows |"
             + "".join(f" R² {g.replace('_model', ', the model’s need')} |" for g in groups),
             "|---|---|---|---|" + "---|" * len(groups)]
    for value, run in zip(sweeps[0]["values"], runs, strict=True):
        rows = [s["runs"][run] for s in sweeps if run in s["runs"]]
        val = np.array([r["best_val_error"] for r in rows])
        test = np.array([r["test"]["error_mean"] for r in rows])
        r2 = [np.array([r["test"].get("anticipation", {}).get(f"r2_{g}", np.nan)
                        for r in rows]) for g in groups]
        lines.append(f"| {value} | {val.mean():.4g} ± {val.std():.2g} | {test.mean():.4g} ± "
                     f"{test.std():.2g} | {rows[0]['test']['n_windows']} |"
                     + "".join(f" {x.mean():.2f} ± {x.std():.2f} |" for x in r2))
    seeds = ", ".join(str(s["seed"]) for s in sweeps)
    lines.append(f"\n`{sweeps[0]['predictor']}`, training seeds {seeds}; mean ± std across "
                 "the seeds (`results/" + name + "/`).")
    for value, run in zip(sweeps[0]["values"], runs, strict=True):
        paired = [s["runs"][run]["test"]["paired"] for s in sweeps
                  if "paired" in (s["runs"].get(run, {}).get("test") or {})]
        if not paired:
            continue
        against = paired[0]["against"].split("=", 1)[1]
        lines += ["", f"| test windows (`{field}` = {value} against {against}) | windows | "
                  "mean error ratio | windows with the lower error |", "|---|---|---|---|"]
        for label in (k for k in paired[0] if k != "against"):
            ratio = np.array([p[label]["error_ratio"] or np.nan for p in paired])
            won = np.array([p[label]["win_rate"] or np.nan for p in paired])
            lines.append(f"| {label} | {paired[0][label]['windows']} | {ratio.mean():.3f} ± "
                         f"{ratio.std():.3f} | {100 * won.mean():.0f} ± {100 * won.std():.0f} % |")
    return "\n".join(lines)


def _mean_std(stats: dict | None, spec: str) -> str:
    """A ``{"mean", "std"}`` entry of a ``--seeds`` results file as ``mean ± std``."""
    if not stats or stats.get("mean") is None:
        return "—"
    return f"{stats['mean']:{spec}} ± {stats['std']:{spec}}"


def _over_seeds(system_name: str, root: Path, study: str = "") -> str:
    """``results/<system>[-<study>]-quick-seeds.json`` (``reproduce --seeds``): each
    predictor's test error, its controller's cost and its anticipation R², mean ± std across
    the seeds."""
    path = results_path(root, system_name, seeds=True, study=study)
    if not path.exists():
        raise RenderError(f"{path} is missing: run `hypermpc reproduce {system_name} --preset "
                          f"quick --seeds 0,1,2 --out DIR` and `python tools/results.py record "
                          f"{system_name} DIR --seeds`")
    results = json.loads(path.read_text())
    system = _system(system_name)
    tasks = [system.results_key(t.name) for t in system.tasks]
    prediction, antic = results["prediction"], results.get("anticipation", {})
    names = list(dict.fromkeys([*prediction, *(n for k in tasks for n in results.get(k, {}))]))

    head = ["predictor / controller", "test error", *(f"{k} cost" for k in tasks)]
    model_need = any("r2_horizontal_model" in a for a in antic.values())
    if antic:
        head.append("R² horizontal force")
    if model_need:
        head.append("R² horizontal, the model’s need")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in names:
        row = [f"`{name}`", _mean_std(prediction.get(name, {}).get("error_mean"), ".4g"),
               *(_mean_std(results.get(k, {}).get(name, {}).get("cost_mean"), ".0f")
                 for k in tasks)]
        if antic:
            row.append(_mean_std(antic.get(name, {}).get("r2_horizontal"), ".2f"))
        if model_need:
            row.append(_mean_std(antic.get(name, {}).get("r2_horizontal_model"), ".2f"))
        lines.append("| " + " | ".join(row) + " |")
    seeds = ", ".join(map(str, results["seeds"]))
    return "\n".join(lines) + (f"\n\nTraining seeds {seeds} on the data of seed "
                               f"{results['data_seed']}; mean ± std across the seeds "
                               f"(`{path.relative_to(root)}`).")


def _race_over_seeds(root: Path) -> str:
    """``results/racing-quick-seeds.json``: each controller's race and its test error, mean
    ± std across the training seeds."""
    path = results_path(root, "racing", seeds=True)
    if not path.exists():
        raise RenderError(f"{path} is missing: run `hypermpc reproduce racing --preset quick "
                          "--seeds 0,1,2 --out DIR` and `python tools/results.py record "
                          "racing DIR --seeds`")
    results = json.loads(path.read_text())
    race, prediction = results["mpc"], results["prediction"]

    columns = (("cost_mean", "total cost ℓ", ".0f"), ("safety_mean", "safety ℓ_s", ".0f"),
               ("track_exits_mean", "track exits", ".2f"), ("lap_time_mean", "lap time [s]",
                                                            ".2f"),
               ("predicted_n_rmse_mean", "plans' n 0.84 s ahead [m]", ".3f"),
               ("predicted_v_x_rmse_mean", "plans' v_x 0.84 s ahead [m/s]", ".3f"))
    lines = ["| controller | test error | " + " | ".join(c[1] for c in columns) + " |",
             "|---|---|" + "---|" * len(columns)]
    for name, row in race.items():
        error = _mean_std(prediction.get(name, {}).get("error_mean"), ".4g")
        lines.append(f"| `{name}` | {error} | " + " | ".join(
            _mean_std(row.get(k), spec) for k, _, spec in columns) + " |")
    seeds = ", ".join(map(str, results["seeds"]))
    return "\n".join(lines) + (f"\n\nTraining seeds {seeds} on the data of seed "
                               f"{results['data_seed']}; each seed's mean over its race "
                               f"episodes, then mean ± std across the seeds "
                               f"(`{path.relative_to(root)}`).")


def _values_mean_std(values, spec: str, std_spec: str | None = None) -> str:
    """``mean ± std`` of the numbers among ``values`` (None: a seed without it); one number
    alone, "—" for none."""
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    if len(values) == 1:  # one seed: its value, no spread
        return f"{values[0]:{spec}}"
    mean, std = np.mean(values), np.std(values)
    std = 0.0 if std <= 1e-12 * max(1.0, abs(mean)) else std  # equal values' rounding noise
    return f"{mean:{spec}} ± {std:{std_spec or spec}}"


def _seed_improves(folder: Path) -> tuple[list[str], list[dict]]:
    """``folder/seed_S/improve.json``'s seeds ``S`` and contents, in seed-folder order."""
    files = sorted(folder.glob("seed_*/improve.json"))
    return ([f.parent.name.removeprefix("seed_") for f in files],
            [json.loads(f.read_text()) for f in files])


def _improve_over_seeds(name: str, root: Path) -> str:
    """``results/<name>/seed_*/improve.json`` (``hypermpc improve``, per training seed or
    ``--seeds``): per round and controller the held-out cost, success and failed solves, the
    test-split error and the error on the held-out closed loop's data (where the run
    measured it), mean ± std across the seeds."""
    seeds, runs = _seed_improves(root / "results" / name)
    names = runs[0]["settings"]["controllers"]

    stats = _values_mean_std
    gated = runs[0]["settings"].get("accept") == "better"
    lines = ["| controller | round | held-out cost | success | failed solves | test error | "
             "closed-loop error |" + (" fine-tuned run kept |" if gated else ""),
             "|---|---|---|---|---|---|---|" + ("---|" if gated else "")]
    for n in names:
        for k in range(len(runs[0]["rounds"])):
            held = [r["rounds"][k]["held_out"].get(n) for r in runs]

            def of(field: str, scale: float = 1.0, held=held):
                return [None if h is None else scale * h[field] for h in held]

            def error(section: str, k=k, n=n):
                return stats([r["rounds"][k].get(section, {}).get(n, {}).get("error_mean")
                              for r in runs], ".3g")

            costs = [c for c in of("cost_mean") if c is not None]
            cost_spec = ".0f" if costs and abs(np.mean(costs)) >= 100 else ".3g"
            lines.append(f"| `{n}` | {k} | {stats(of('cost_mean'), cost_spec)} | "
                         f"{stats(of('success_rate', 100), '.0f')} % | "
                         f"{stats(of('solver_failure_rate', 100), '.0f')} % | "
                         f"{error('prediction')} | {error('closed_loop')} |"
                         + (f" {_kept(runs, k, n)} |" if gated else ""))
    settings = runs[0]["settings"]
    return "\n".join(lines) + (
        f"\n\nTraining seed{'s' if len(seeds) > 1 else ''} {', '.join(seeds)}; "
        f"{settings['episodes']} closed-loop episodes "
        f"per controller and round, fine-tuned on the {settings.get('future', 'applied')} "
        "controls" + ("" if settings.get("lr") is None else f" at learning rate {settings['lr']:g}")
        + (" with θ_const held at the offline run's" if settings.get("freeze_theta_const")
           else "")
        + ("; a round's fine-tuned run kept only where it drove that round's training "
           "episodes at a lower cost and no lower success (`--accept better`), in how many "
           "seeds" if gated else "") + "; held-out cost on "
        + (f"{settings['held_out']} of " if settings.get("held_out") else "")
        + "the task's own initial conditions, the test error on the "
        "original test split, the closed-loop error on the held-out loop's own data"
        + ("; mean ± std across the seeds" if len(runs) > 1 else "") + f" (`results/{name}/`).")


def _kept(runs: list[dict], k: int, name: str) -> str:
    """In how many of ``runs`` the gate kept round ``k``'s fine-tuned run of ``name``."""
    kept = [r["rounds"][k].get("acceptance", {}).get(name, {}).get("accepted") for r in runs]
    kept = [a for a in kept if a is not None]
    return "—" if not kept else f"{int(sum(kept))} of {len(kept)}"


def _improve_data(name: str, root: Path) -> str:
    """``results/<name>/seed_*/data_by_round.json`` (``improve``): per controller and round
    what its held-out loop drove like — each signal's 95th percentile of magnitude, each
    control's share of samples at the data's maximum — against the original training
    data, mean ± std across the seeds."""
    files = sorted((root / "results" / name).glob("seed_*/data_by_round.json"))
    seeds = [f.parent.name.removeprefix("seed_") for f in files]
    runs = [json.loads(f.read_text()) for f in files]
    states, controls = runs[0]["signals"]["states"], runs[0]["signals"]["controls"]
    head = [f"\\|{n}\\| p95" for n in (*states, *controls)] + \
        [f"{n} at its maximum" for n in controls]

    def cells(rows: list[dict | None]) -> list[str]:
        p95 = [_values_mean_std([None if r is None else float(f"{r[n]['abs_p95']:.6g}")
                                 for r in rows], ".3g")  # a bound's float noise: no spread
               for n in (*states, *controls)]
        share = [_values_mean_std([None if r is None else 100 * r[n]["at_max"] for r in rows],
                                  ".0f") + " %" for n in controls]
        return p95 + share

    lines = ["| data | " + " | ".join(head) + " |", "|---|" + "---|" * len(head),
             "| the original training split | " + " | ".join(
                 cells([r["original"] for r in runs])) + " |"]
    names = [n for n in runs[0]["rounds"]["0"]]
    for n in names:
        for k in sorted(runs[0]["rounds"], key=int):
            lines.append(f"| `{n}`, round {k} | " + " | ".join(
                cells([r["rounds"].get(k, {}).get(n) for r in runs])) + " |")
    return "\n".join(lines) + (
        f"\n\nEach round's held-out closed loop (the same initial conditions every round) "
        f"against the training split of the original data, the signals as logged (an angle "
        f"unwrapped: its magnitude counts whole turns); at its maximum: a magnitude of at "
        f"least {runs[0]['at_max_share']:g} × the original data's largest; training seed"
        f"{'s' if len(seeds) > 1 else ''} {', '.join(seeds)}"
        + ("; mean ± std across the seeds" if len(runs) > 1 else "") + f" (`results/{name}/`).")


def _improve_theta(name: str, root: Path) -> str:
    """``results/<name>/seed_*/improve.json``'s ``theta_const``: every improved run's
    constant parameters per round, mean ± std across the seeds."""
    seeds, runs = _seed_improves(root / "results" / name)
    names = runs[0]["settings"]["controllers"]
    params = list(dict.fromkeys(p for r in runs for row in r["rounds"]
                                for t in row.get("theta_const", {}).values() for p in t))
    if not params:
        raise RenderError(f"results/{name}: no theta_const recorded")
    lines = ["| controller | round | " + " | ".join(f"`{p}`" for p in params) + " |",
             "|---|---|" + "---|" * len(params)]
    for n in names:
        for k in range(len(runs[0]["rounds"])):
            cells = [_values_mean_std([r["rounds"][k].get("theta_const", {}).get(n, {}).get(p)
                                for r in runs], ".3g", ".2g") for p in params]
            lines.append(f"| `{n}` | {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + (
        "\n\nEach round's runs' constant parameters (θ_const: what HyperPM's trajectory is "
        f"anchored to), mean ± std across the training seeds {', '.join(seeds)} "
        f"(`results/{name}/`).")


def _task_episodes(improve: dict) -> int:
    """The episodes of an ``improve`` run's task at its preset (its held-out number before
    ``--held-out`` was recorded)."""
    task = _system(improve["system"]).task(improve["task"])
    return task.settings_for(improve["preset"]).n_episodes


def _improve_timing(root: Path) -> str:
    """Every committed ``improve`` run's size and wall time: ``results/<name>/improve.json``
    (``--seeds``) or ``results/<name>/seed_0/improve.json`` (one training seed)."""
    lines = ["| run | system, preset | training seeds | rounds | episodes a round | held out | "
             "controllers | wall time [min] | cores |", "|---|---|---|---|---|---|---|---|---|"]
    for folder in sorted((root / "results").glob("*/seed_0")):
        folder = folder.parent
        if (folder / "improve.json").exists():  # one --seeds command
            runs = [json.loads((folder / "improve.json").read_text())]
            seeds = runs[0]["seeds"]
        else:  # a command per training seed
            seeds, runs = _seed_improves(folder)
            if not runs:
                continue
        data, s = runs[0], runs[0]["settings"]
        prov = folder / "provenance.json"
        cores = json.loads(prov.read_text()).get("cpu_count", "—") if prov.exists() else "—"
        lines.append(
            f"| `{folder.name}` | {data['system']}, {data['preset']} | "
            f"{', '.join(map(str, seeds))} | {s['rounds']} | {s['episodes']} | "
            f"{s.get('held_out') or _task_episodes(data)} | {', '.join(s['controllers'])} | "
            + ", ".join(f"{r['timing']['total_s'] / 60:.0f}" for r in runs) + f" | {cores} |")
    return "\n".join(lines) + (
        "\n\nEach `hypermpc improve` command's wall time (`timing.total_s` of its "
        "`improve.json`: one for a `--seeds` run, one per seed where each seed was its own "
        "command; training the offline runs it starts from not included), its jobs on one "
        "pool of two processes; a run's `provenance.json` says what else shared the cores.")


def record_control(root: Path, name: str, folder: Path, command: str,
                   checkout: Path | None = None, wall_s: float | None = None) -> Path:
    """``folder/seed_S/CONTROLLER/control.json`` (``hypermpc control`` per training seed and
    controller) -> ``results/<name>.json``: each controller's episode costs per seed, with
    the provenance. The folder's name is the controller's label (two runs of one predictor,
    e.g. trained with different budgets, are two controllers)."""
    checkout = root if checkout is None else checkout
    files = sorted(folder.glob("seed_*/*/control.json"))
    if not files:
        raise RenderError(f"{folder}/seed_*/*/control.json are missing")
    controllers: dict[str, dict] = {}
    system = task = settings = None
    for f in files:
        c = json.loads(f.read_text())
        system, task, settings = c["system"], c["task"], c["settings"]
        seed = f.parent.parent.name.removeprefix("seed_")
        summary = c["mpc"][c["controller"]]
        controllers.setdefault(f.parent.name, {})[seed] = {
            "cost_mean": summary["cost_mean"], "success_rate": summary["success_rate"],
            "solver_failure_rate": summary["solver_failure_rate"],
            "n_episodes": summary["n_episodes"],
            "costs": [e["cost"] for e in c["episodes"]]}
    payload = {"system": system, "task": task, "settings": settings,
               "controllers": controllers,
               "provenance": {"commit": _git(checkout, "rev-parse", "HEAD"),
                              "local_changes": bool(_git(checkout, "status", "--porcelain",
                                                         "--untracked-files=no")),
                              "recorded": datetime.datetime.now(datetime.UTC).strftime(
                                  "%Y-%m-%d"),
                              "command": command, "wall_s": wall_s}}
    out = root / "results" / f"{name}.json"
    out.write_text(json.dumps(payload, indent=1) + "\n")
    return out


def _control_over_seeds(name: str, root: Path) -> str:
    """``results/<name>.json`` (:func:`record_control`): each controller's mean episode cost
    and success (the drone's tracked fraction), mean ± std across the training seeds."""
    import numpy as np

    path = root / "results" / f"{name}.json"
    results = json.loads(path.read_text())
    tracking = results["task"] == "tracking"
    ref = results["controllers"].get("const_l", {})
    lines = ["| controller | cost | " + ("cost / `const_l`'s | " if ref else "")
             + ("tracked" if tracking else "success") + " | episodes with a failed solve |",
             "|---|---|---|---|" + ("---|" if ref else "")]
    for controller, per_seed in results["controllers"].items():
        seeds = sorted(per_seed)
        cost = np.array([per_seed[s]["cost_mean"] for s in seeds])
        rel = (np.array([per_seed[s]["cost_mean"] / ref[s]["cost_mean"] for s in seeds])
               if all(s in ref for s in seeds) else None)
        tracked = np.array([per_seed[s]["success_rate"] for s in seeds])
        failed = np.array([per_seed[s]["solver_failure_rate"] for s in seeds])
        spec = ".0f" if abs(cost.mean()) >= 100 else ".3g"
        lines.append(f"| `{controller}` | {cost.mean():{spec}} ± {cost.std():{spec}} | "
                     + (("—" if rel is None else f"{rel.mean():.3f} ± {rel.std():.3f}") + " | "
                        if ref else "")
                     + f"{_pct(tracked.mean())} | {_pct(failed.mean())} |")
    first = next(iter(results["controllers"].values()))
    n = next(iter(first.values()))["n_episodes"]
    seeds = ", ".join(sorted(first))
    what = (f"test paths of {results['settings']['episode_s']:g} s" if tracking else
            f"episodes of {results['settings']['episode_s']:g} s from the task's initial "
            "conditions")
    return "\n".join(lines) + (f"\n\n{n} {what} per controller and training seed ({seeds}); "
                               "mean ± std across the seeds of each seed's mean "
                               f"(`{path.relative_to(root)}`).")


def _checks(system_name: str, root: Path) -> str:
    from hypermpc.experiment.checks import render_checks
    return "\n".join(render_checks(load_results(root, system_name)["checks"]))


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f}"


def _quickstart_time(root: Path) -> str:
    results = load_results(root, "pendulum")
    wall = results["provenance"].get("wall_s") or results["timing"]["total_s"]
    return (f"(measured: {_minutes(wall)} min on the project's 2-core machine, installation "
            "included; a busier machine takes longer)")


def _environment(system_name: str, root: Path) -> str:
    env = load_results(root, system_name)["environment"]
    p = env["packages"]
    return (f"Measured with Python {env['python']}, JAX {p.get('jax')}, MuJoCo "
            f"{p.get('mujoco')} and CasADi {p.get('casadi')} on {env['machine']} "
            f"(`results/{system_name}-quick.json`).")


def _time(system_name: str, root: Path) -> str:
    results = load_results(root, system_name)
    wall = results["provenance"].get("wall_s")
    total = results["timing"]["total_s"]
    text = f"`reproduce` took {_minutes(total)} min"
    if wall:
        text += f" ({_minutes(wall)} min with the installation in a fresh environment)"
    return text + " on the project's 2-core machine."


BENCHMARKS = (
    # key, what, target
    ("train_step_ms", "pendulum HyperPM training step (batch 128 × 250 steps), ms", "≤ 5"),
    ("train_step_speedup_vs_per_call", "the same, one epoch per call vs one call per step",
     "≥ 2.5"),
    ("train_step_roofline_fraction", "the step's FLOP rate / a float32 matmul's, same run", ""),
    ("drone_train_step_hyperpm_ms", "drone HyperPM training step (batch 128 × 100 steps), ms",
     ""),
    ("drone_train_step_res_ms", "drone `res` training step, ms", ""),
    ("drone_train_step_hyperpm_res_ms", "drone `hyperpm_res` training step, ms", ""),
    ("drone_train_step_hyperpm_res_over_res", "`hyperpm_res` / `res` step time, same run",
     "≤ 1.5"),
    ("hyperpm_inference_ms", "HyperPM inference, one sample → 250 × 5 θ, ms", "≤ 0.04"),
    ("datagen_speedup_vs_bare_mj_step", "pendulum data generation vs a bare `mj_step` loop",
     "≥ 1.5"),
    ("mpc_step_ms_n80", "pendulum MPC step, N = 80, stage-wise θ, ms", "≤ 2"),
    ("stagewise_over_const_ratio", "stage-wise / constant θ, N = 80", "≤ 1.1"),
    ("ipopt_over_realtime_ratio", "IPOPT / real-time iteration, N = 80", "≥ 5"),
    ("hyperpm_mpc_total_ms_n350", "HyperMPC step (inference + solve), swing-up N = 350, ms",
     "< 10"),
    ("swingup_mpc_step_p95_ms", "swing-up MPC step p95, ms", "< 10"),
    ("drone_mpc_step_ms_n160", "drone MPC step, N = 160, ms", "≤ 6"),
    ("drone_mpc_step_p95_ms_n160", "drone MPC step p95, N = 160, ms", "≤ 10"),
    ("drone_hyperpm_mpc_total_ms_n160", "drone HyperMPC step (inference + solve), ms", "< 10"),
    ("racing_mpc_step_ms_n80", "racing HyperMPC step (inference + solve), N = 80, ms", "≤ 3"),
    ("racing_mpc_step_p95_ms_n80", "racing HyperMPC step p95, N = 80, ms", "< 33"),
    ("racing_stagewise_over_const_ratio", "racing solve, stage-wise / constant θ, N = 80",
     "≤ 1.1"),
)


DRONE_BENCHMARKS = (
    ("drone_mpc_step_ms_n160", "MPC step, N = 160, HPIPM called directly, ms", "≤ 6"),
    ("drone_mpc_step_p95_ms_n160", "the same, p95, ms", "≤ 10"),
    ("drone_mpc_step_ms_n160_casadi", "the same OCP through CasADi's HPIPM interface, ms", ""),
    ("drone_hyperpm_mpc_total_ms_n160", "HyperMPC step (inference + solve), ms", "< 10"),
    ("drone_res_mpc_step_ms_n160", "residual model's MPC step (the network's weights as "
     "stage parameters), ms", ""),
    ("drone_datagen_300_episodes_wall_s", "generating 300 episodes of 20 s, s", ""),
    ("drone_datagen_sim_s_per_wall_s", "data generation, simulated s per wall s", ""),
    ("drone_train_step_hyperpm_res_over_res", "`hyperpm_res` / `res` training step, same run",
     "≤ 1.5"),
)
"""The drone's figures of the benchmarks' run (docs/drone.md, "Speed")."""


def _benchmarks(root: Path, rows=None) -> str:
    path = root / "benchmarks" / "results.json"
    if not path.exists():
        raise RenderError(f"{path} is missing: run `python benchmarks/run.py --json {path}`")
    data = json.loads(path.read_text())
    figures = data["figures"]
    lines = ["| figure | what | measured | target |", "|---|---|---|---|"]
    for key, what, target in rows or BENCHMARKS:
        if key in figures:
            lines.append(f"| `{key}` | {what} | {figures[key]:.3g} | {target or '—'} |")
    env = data["environment"]
    return "\n".join(lines) + (
        f"\n\nOne run of `python benchmarks/run.py --json benchmarks/results.json` on "
        f"{env['machine']} ({data.get('cpu_count', '?')} cores), Python {env['python']}, JAX "
        f"{env['packages'].get('jax')}, CasADi {env['packages'].get('casadi')}, MuJoCo "
        f"{env['packages'].get('mujoco')}; every figure of that run is in the file.")


ACADOS_CASES = (("n80", "pendulum, N = 80, soft torque bound"),
                ("n80_hard", "pendulum, N = 80, hard torque bound"),
                ("n350", "pendulum, the swing-up's N = 350"),
                ("coarse60", "pendulum, 60 graded intervals"),
                ("drone_n160", "drone tracking, N = 160"),
                ("racing", "racing, N = 80 (external cost)"))
"""``benchmarks/acados_compare.py``'s cases (key suffix, what)."""


def _acados(root: Path) -> str:
    path = root / "benchmarks" / "acados_compare.json"
    if not path.exists():
        raise RenderError(f"{path} is missing: run `python benchmarks/acados_compare.py "
                          f"--json {path}`")
    data = json.loads(path.read_text())
    f = data["figures"]
    lines = ["| case | ours, ms | acados (fastest variant), ms | ours / acados | largest "
             "closed-loop state difference |", "|---|---|---|---|---|"]
    for case, what in ACADOS_CASES:
        if f"ours_step_ms_{case}" not in f:
            continue
        best = f.get(f"acados_best_variant_{case}")
        theirs = (f"{f[f'acados_{best}_step_ms_{case}']:.3g} (`{best}`)" if best else "—")
        ratio = f"{f[f'ours_over_acados_ratio_{case}']:.3g}" if best else "—"
        dev = f"{f[f'acados_{best}_max_state_dev_{case}']:.2g}" if best else "—"
        lines.append(f"| `{case}`: {what} | {f[f'ours_step_ms_{case}']:.3g} | {theirs} | "
                     f"{ratio} | {dev} |")
    env = data["environment"]
    return "\n".join(lines) + (
        f"\n\nMedian step over {f['acados_compare_repeats']} closed-loop steps, ours the mean of "
        "its runs before and after acados'; one run of `python benchmarks/acados_compare.py "
        f"--json benchmarks/acados_compare.json` on {env['machine']} "
        f"({data.get('cpu_count', '?')} cores), CasADi {env['packages'].get('casadi')}.")


def tables(root: Path) -> dict[str, Callable[[], str]]:
    """Block name -> function giving its markdown."""
    out = {f"{s}.prediction": (lambda s=s: _prediction(s, root))
           for s in ("pendulum", "f1tenth", "racing")}
    out["drone.prediction"] = lambda: _drone_prediction(root)
    out["pendulum.swingup"] = lambda: _swingup(root)
    out["drone.tracking"] = lambda: _tracking(root)
    out["racing.race"] = lambda: _race(root)
    out["racing.race-prediction"] = lambda: _race_prediction(root)
    out["quickstart.time"] = lambda: _quickstart_time(root)
    out["drone.seeds"] = lambda: _over_seeds("drone", root)
    out["racing.seeds"] = lambda: _race_over_seeds(root)
    out["benchmarks.table"] = lambda: _benchmarks(root)
    out["benchmarks.drone"] = lambda: _benchmarks(root, DRONE_BENCHMARKS)
    out["benchmarks.acados"] = lambda: _acados(root)
    out["improve.timing"] = lambda: _improve_timing(root)
    for path in sorted((root / "results").glob("*-control-seeds.json")):
        out[f"control.{path.stem}"] = lambda n=path.stem: _control_over_seeds(n, root)
    for folder in sorted((root / "results").glob("*/seed_0")):  # a sweep per seed
        name = folder.parent.name
        if (folder / "improve.json").exists():
            out[f"improve.{name}"] = lambda name=name: _improve_over_seeds(name, root)
            out[f"improve-theta.{name}"] = lambda name=name: _improve_theta(name, root)
            if (folder / "data_by_round.json").exists():
                out[f"improve-data.{name}"] = lambda name=name: _improve_data(name, root)
        else:
            out[f"sweep.{name}"] = lambda name=name: _sweep_over_seeds(name, root)
    for s in SYSTEMS:
        for section in _system(s).sections:
            out[f"{s}.section.{section.key}"] = lambda s=s, k=section.key: _section(s, k, root)
        out[f"{s}.checks"] = lambda s=s: _checks(s, root)
        out[f"{s}.environment"] = lambda s=s: _environment(s, root)
        out[f"{s}.time"] = lambda s=s: _time(s, root)
        for path in sorted((root / "results").glob(f"{s}-*-quick-seeds.json")):
            study = path.name[len(s) + 1:-len("-quick-seeds.json")]
            out[f"{s}.seeds.{study}"] = lambda s=s, st=study: _over_seeds(s, root, st)
    return out


def render_text(text: str, root: Path) -> str:
    """``text`` with every block rewritten from the results under ``root``."""
    known = tables(root)

    def one(match: re.Match) -> str:
        name = match.group("name")
        if name not in known:
            raise RenderError(f"unknown block {name!r}; known: {sorted(known)}")
        return f"{match.group(1)}{known[name]()}\n{match.group(4)}"

    return BLOCK.sub(one, text)


def render(root: Path = ROOT, check: bool = False) -> list[str]:
    """Rewrite (or with ``check`` only compare) the documents; returns the stale ones."""
    stale = []
    for name in DOCUMENTS:
        path = root / name
        if not path.exists():
            continue
        text = path.read_text()
        new = render_text(text, root)
        if new != text:
            stale.append(name)
            if not check:
                path.write_text(new)
    return stale


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Committed results and rendered tables.")
    sub = parser.add_subparsers(dest="action", required=True)
    rec = sub.add_parser("record", help="copy a quick run's results.json into results/")
    rec.add_argument("system", choices=SYSTEMS)
    rec.add_argument("run_dir", type=Path)
    rec.add_argument("--wall-s", type=float, default=None,
                     help="wall time of the whole command, installation included, s")
    rec.add_argument("--command", default="", help="the command that produced the run")
    rec.add_argument("--checkout", type=Path, default=None,
                     help="the clone the run was made from (default: this repository)")
    rec.add_argument("--seeds", action="store_true",
                     help="a `reproduce --seeds` run: results/<system>-quick-seeds.json")
    rec.add_argument("--study", default="",
                     help="a run of another configuration: results/<system>-STUDY-quick[-seeds]"
                          ".json, rendered as the block <system>.seeds.STUDY")
    rc = sub.add_parser("record-control",
                        help="control.json per seed and controller into results/NAME.json")
    rc.add_argument("name", help="results/NAME.json; NAME ends in -control-seeds")
    rc.add_argument("folder", type=Path, help="FOLDER/seed_S/CONTROLLER/control.json")
    rc.add_argument("--command", default="", help="the commands that produced them")
    rc.add_argument("--checkout", type=Path, default=None)
    rc.add_argument("--wall-s", type=float, default=None)
    ren = sub.add_parser("render", help="rewrite the rendered blocks of the documents")
    ren.add_argument("--check", action="store_true", help="only report stale blocks")
    args = parser.parse_args(argv)
    try:
        if args.action == "record-control":
            if not args.name.endswith("-control-seeds"):
                raise RenderError("NAME must end in -control-seeds (the renderer finds it so)")
            print(record_control(ROOT, args.name, args.folder, args.command, args.checkout,
                                 args.wall_s))
            return 0
        if args.action == "record":
            print(record(ROOT, args.system, args.run_dir, args.wall_s, args.command,
                         args.checkout, args.seeds, args.study))
            return 0
        stale = render(ROOT, check=args.check)
    except RenderError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if stale:
        print(("stale: " if args.check else "rendered: ") + ", ".join(stale))
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
