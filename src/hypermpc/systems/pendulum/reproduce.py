"""``hypermpc reproduce pendulum``: generate -> train all predictors -> evaluate -> report."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from hypermpc._io import atomic_write_json, atomic_write_text
from hypermpc.evaluation.figures import plot_parameter_trajectories, plot_rollouts
from hypermpc.evaluation.report import prediction_section, prediction_table
from hypermpc.pipeline import evaluate_runs, train_run
from hypermpc.predictors import PREDICTOR_NAMES
from hypermpc.reproduce import completed_run, default_workers, paired_against, train_predictors
from hypermpc.systems.pendulum.control import (
    CONTROLLERS,
    ORACLE_EPISODES,
    SWINGUP_PRESETS,
    episode_record,
    run_swingup,
)
from hypermpc.systems.pendulum.experiment import PAPER_TABLE1, PENDULUM_SYSTEM

__all__ = ["reproduce_pendulum", "select_illustration_windows"]


def select_illustration_windows(contact: np.ndarray, episodes: np.ndarray, count: int = 4
                                ) -> list[int]:
    """Pick test windows to plot by a rule that ignores every model's error.

    Windows where the gears are in contact about half of the time, with few but long
    engaged/disengaged phases (so a drop of the gear ratio can be seen at the spline's
    resolution), at most one per episode.

    Args:
        contact: ``[N, H]`` hidden contact flag of each window (1 = gears in contact).
        episodes: ``[N]`` episode index of each window.
    """
    fraction = contact.mean(axis=1)
    changes = np.abs(np.diff(contact, axis=1)).sum(axis=1)
    # distance from half contact, then prefer 2-8 transitions, then fewer transitions
    score = np.abs(fraction - 0.5) + 0.5 * ((changes < 2) | (changes > 8)) + 0.01 * changes
    chosen, used = [], set()
    for idx in np.argsort(score, kind="stable"):
        if episodes[idx] in used:
            continue
        chosen.append(int(idx))
        used.add(episodes[idx])
        if len(chosen) == count:
            break
    return chosen


def reproduce_pendulum(out_dir: str | Path, preset_name: str = "quick", *,
                       data_path: str | Path | None = None, seed: int = 0,
                       progress_factory=None, log=print, workers: int | None = None,
                       reuse_runs: bool = False, mpc: bool = True) -> dict:
    """Run the whole prediction experiment and write ``results.json``, ``report.md``, figures.

    Args:
        out_dir: output folder (``data/``, ``runs/<name>/``, ``figures/``, report files).
        preset_name: ``quick`` or ``paper``.
        data_path: use this dataset instead of generating one.
        seed: seed of data generation and training.
        progress_factory: ``(description) -> progress(total)`` for the trainer, or None.
        log: function printing one status line.
        workers: processes for the models initialised from ``const_l`` (default: one per
            CPU core, at most 2 — each XLA process keeps about one core busy).
        reuse_runs: keep run directories of an earlier call whose training completed with
            the same predictor, preset and seed instead of training them again.
        mpc: also run the swing-up MPC experiment (Table 1's MPC columns), with the oracle's
            constant model trained on generated no-backlash data.
    """
    workers = default_workers() if workers is None else workers
    t_start = time.perf_counter()
    out = Path(out_dir)
    system = PENDULUM_SYSTEM
    preset = system.preset(preset_name)
    if data_path is None:
        data_path = out / "data"
        if not (Path(data_path) / "schema.json").exists():
            log(f"generating {preset.n_episodes} episodes of the pendulum with backlash ...")
            t0 = time.perf_counter()
            system.generate(data_path, preset.n_episodes, seed)
            log(f"  done in {time.perf_counter() - t0:.1f} s -> {data_path}")
    order = [s.name for s in preset.predictors]
    runs_dir = out / "runs"
    outcomes = train_predictors(system, preset, data_path, runs_dir, seed=seed,
                                workers=workers, reuse_runs=reuse_runs,
                                progress_factory=progress_factory, log=log)
    timings = {n: outcomes[n]["seconds"] for n in order}
    mpc_runs = None
    if mpc:
        oracle_dir, oracle_outcome = _train_oracle_base(out, preset, seed, reuse_runs, log)
        outcomes["oracle"] = oracle_outcome
        timings["oracle (no-backlash const_l)"] = oracle_outcome["seconds"]
        mpc_runs = {n: runs_dir / n for n in CONTROLLERS if n in order}
        mpc_runs["oracle"] = oracle_dir
    notes = [f"`{n}`: {outcomes[n]['status']}" for n in order
             if outcomes[n]["status"] != "completed"]
    run_dirs = {n: runs_dir / n for n in order}

    log("evaluating on the test episodes ...")
    results = evaluate_runs(data_path, [run_dirs[n] for n in order])
    ordered = {n: results[n] for n in PREDICTOR_NAMES if n in results}
    metrics = {n: r["metrics"] for n, r in ordered.items()}
    figures = _figures(out / "figures", ordered, system)
    swing = None
    if mpc_runs is not None:
        config = SWINGUP_PRESETS[preset.name]
        log(f"swing-up MPC: {len(mpc_runs)} controllers × {config.n_episodes} episodes of "
            f"{config.episode_s:g} s, N = {config.n_nodes} ...")
        t0 = time.perf_counter()
        swing = run_swingup(mpc_runs, config, workers=workers, log=log)
        timings["mpc"] = time.perf_counter() - t0
        figures += mpc_figures(out / "figures", swing, config)
    payload = {
        "system": system.name, "preset": preset.name,
        "prediction": prediction_section(metrics),
        "timing": {"total_s": time.perf_counter() - t_start,
                   "train_s": timings},
        "settings": {"history": preset.history, "horizon": preset.horizon,
                     "n_episodes": preset.n_episodes, "split_seed": preset.split_seed,
                     "seed": seed},
    }
    if swing is not None:
        payload["mpc"] = {n: r["summary"] for n, r in swing.items()}
        payload["mpc_settings"] = asdict(SWINGUP_PRESETS[preset.name])
        payload["mpc_episodes"] = {n: [episode_record(e) for e in r["episodes"]]
                                   for n, r in swing.items()}
    payload["paired"] = paired_against(ordered)
    payload["validation_error"] = {n: outcomes[n]["best_val_error"] for n in ordered}
    if "hyperpm" in ordered:
        payload["hyperpm_gear_ratio_by_contact"] = _gear_ratio_by_contact(ordered["hyperpm"])
    atomic_write_json(out / "results.json", payload)
    atomic_write_text(out / "report.md", _report(payload, metrics, figures, notes, out))
    payload["timing"]["total_s"] = time.perf_counter() - t_start
    atomic_write_json(out / "results.json", payload)
    log(f"wrote {out / 'results.json'} and {out / 'report.md'}")
    return payload


def _train_oracle_base(out: Path, preset, seed: int, reuse: bool, log) -> tuple[Path, dict]:
    """The oracle's constant model: ``const_l`` trained on generated no-backlash data."""
    data = out / "data_no_backlash"
    n_episodes = ORACLE_EPISODES.get(preset.name, preset.n_episodes)
    if not (data / "schema.json").exists():
        log(f"generating {n_episodes} episodes without backlash for the oracle ...")
        PENDULUM_SYSTEM.generate(data, n_episodes, seed + 1, backlash=False)
    run_dir = out / "runs" / "oracle_base"
    spec = preset.spec("const_l")
    t0 = time.perf_counter()
    train = preset.train_config("const_l", seed=seed)
    done = completed_run(run_dir, spec, preset.name, seed, train) if reuse else None
    if done is None:
        result = train_run(PENDULUM_SYSTEM.name, "const_l", data, run_dir,
                           preset_name=preset.name, seed=seed)
        done = {"best_val_error": result.best_val_error, "best_epoch": result.best_epoch}
    outcome = {**done, "seconds": time.perf_counter() - t0, "status": "completed",
               "mode": spec.mode, "batch_size": spec.batch_size}
    log(f"  oracle base (const_l without backlash): validation error "
        f"{outcome['best_val_error']:.3g} ({outcome['seconds']:.0f} s)")
    return run_dir, outcome


def mpc_figures(fig_dir: Path, swing: dict, config, n_show: int = 3) -> list[Path]:
    """Closed-loop q(t), τ(t) of every controller on the same episodes; HyperPM's θ."""
    from hypermpc.evaluation.mpc_figures import plot_closed_loop, plot_closed_loop_parameters
    from hypermpc.models import PENDULUM

    names = list(swing)
    episodes = {n: swing[n]["episodes"][:n_show] for n in names}
    first = episodes[names[0]]
    t = np.arange(first[0].states.shape[0]) * config.dt
    labels = [f"episode {k} (q0 = {ep.x0[0]:.2f} rad, dq0 = {ep.x0[1]:.2f} rad/s)"
              for k, ep in enumerate(first)]
    # q is the simulator's unwrapped angle; the target lines repeat every 2π
    traj = {n: [ep.states for ep in episodes[n]] for n in names}
    paths = [plot_closed_loop(fig_dir / "mpc_swingup.png", t, traj,
                              [(0, "q [rad]"), (2, "τ [N m]")], labels,
                              target=[np.pi, None], target_period=[2 * np.pi, None])]
    if "hyperpm" in swing:
        eps = swing["hyperpm"]["episodes"]
        k = next((i for i, e in enumerate(eps) if e.success), 0)
        ep = eps[k]
        theta_const = swing["hyperpm"]["theta_const"]
        tt = t[:-1]
        paths.append(plot_closed_loop_parameters(
            fig_dir / "mpc_hyperpm_parameters.png", tt, ep.theta, theta_const,
            PENDULUM.parameter_names, shade=ep.contact[:-1].astype(float),
            shade_label="gears apart", states=ep.states[:-1],
            title=f"HyperPM's θ for the first MPC interval during swing-up episode {k}"))
    return paths


def _figures(fig_dir: Path, results: dict, system) -> list[Path]:
    any_result = next(iter(results.values()))
    windows = any_result["windows"]
    contact = windows.extras.get("contact")
    if contact is None:
        contact = np.ones(windows.states.shape[:2])
    chosen = select_illustration_windows(contact, windows.episode)
    dt = any_result["config"]["sample_time"]
    t = np.arange(windows.states.shape[1]) * dt
    labels = [f"test window {i} (episode {windows.episode[i]}, start {windows.start[i]})"
              for i in chosen]
    # angles relative to the window's first sample: spinning windows reach tens of radians
    offset = windows.states[chosen][:, :1, :] * np.array([1.0, 0.0])
    truth = windows.states[chosen] - offset
    preds = {n: r["predicted"][chosen] - offset for n, r in results.items()}
    span = [(truth[..., s].min(), truth[..., s].max()) for s in range(truth.shape[2])]
    ylims = [(lo - 0.5 * (hi - lo) - 0.5, hi + 0.5 * (hi - lo) + 0.5) for lo, hi in span]
    paths = [plot_rollouts(fig_dir / "prediction_rollouts.png", t, truth, preds,
                           ["q − q(0) [rad]", "dq [rad/s]"], labels, ylims)]
    if "hyperpm" in results:
        r = results["hyperpm"]
        theta = r["theta_half"][chosen][:, ::2]  # samples at the state times
        paths.append(plot_parameter_trajectories(
            fig_dir / "hyperpm_parameters.png", t, theta, system.model.parameter_names,
            contact[chosen], "gears in contact", np.asarray(r["predictor"].theta_const),
            labels))
    return paths


def _gear_ratio_by_contact(result: dict) -> dict:
    """Mean predicted gr / θ_const while the gears are in contact and while they are not."""
    windows = result["windows"]
    contact = windows.extras.get("contact")
    if contact is None:
        return {}
    index = result["predictor"].model.parameter_index("gr")
    theta = result["theta_half"][:, ::2, index]  # at the state samples
    ratio = theta / float(np.asarray(result["predictor"].theta_const)[index])
    engaged = contact > 0.5
    return {"in_contact": float(ratio[engaged].mean()),
            "out_of_contact": float(ratio[~engaged].mean()),
            "fraction_out_of_contact": float((~engaged).mean())}


def _report(payload: dict, metrics: dict, figures: list[Path], notes: list[str], out: Path
            ) -> str:
    pred = payload["prediction"]
    lines = [
        f"# Pendulum with backlash — long-horizon prediction ({payload['preset']} preset)",
        "",
        f"Horizon {payload['settings']['horizon']} samples at 100 Hz, history "
        f"{payload['settings']['history']} samples, {payload['settings']['n_episodes']} "
        "episodes split 70/20/10 by episode. Error = per-window mean of (q̂ − q)² + "
        "(dq̂ − dq)² over the horizon and the two states (t = 0 included), mean ± std over "
        "test windows (SPEC §5). Paper: Table 1 (prediction columns) and the EAC ablation "
        "table for `hyperpm_eac`.",
        "",
        prediction_table(metrics, PAPER_TABLE1, reference="const_s"),
        "",
        "## Checks against the paper",
        "",
    ]
    lines += _checks(pred)
    gr = payload.get("hyperpm_gear_ratio_by_contact")
    if gr:
        lines += ["", f"HyperPM's predicted gear ratio relative to θ_const, averaged over all "
                  f"test windows: {gr['in_contact']:.3f} while the gears are in contact, "
                  f"{gr['out_of_contact']:.3f} while they are not "
                  f"({100 * gr['fraction_out_of_contact']:.0f} % of the samples). In the "
                  "paper's figure gr drops towards 0 in free play."]
        if gr["out_of_contact"] > gr["in_contact"] - 0.1:
            lines += ["", "**Not reproduced: the gear ratio does not drop in free play** in "
                      "this run. HyperPM's gains come from modulating the other parameters "
                      "(m, l, b; see `figures/hyperpm_parameters.png`). A plausible reason: "
                      "the constant model's m and l describe the inertia of link *and* motor "
                      "rotor together, so while the gears are apart the link alone differs in "
                      "inertia and in the gravity term, and gr → 0 alone is not the best "
                      "correction; the L1 penalty n_reg also charges |Δ| = 1 for it. Longer "
                      "training (`--preset paper`) may change this; we have not run it."]
    val = payload.get("validation_error", {})
    if val:
        lines += ["", "Best validation error (model selection; validation stride 50): "
                  + ", ".join(f"`{n}` {v:.4g}" for n, v in val.items()) + "."]
    if payload.get("paired"):
        lines += ["", "Paired comparison on the same test windows — fraction of windows where "
                  "`hyperpm`'s error is lower: " + ", ".join(
                      f"vs `{n}` {v:.2f}" for n, v in payload["paired"].items()) + ". The "
                  "mean error is dominated by the few windows where a rollout diverges "
                  "(std ≫ mean); the median and the win rates show the typical window."]
    if payload.get("mpc"):
        lines += ["", _mpc_section(payload)]
    lines += ["", "## Why our numbers differ from the paper's", ""] + _DIFFERENCES
    if payload["preset"] == "quick":
        lines += [_QUICK_NOTE]
    if notes:
        lines += ["", "## Training notes", ""] + [f"- {n}" for n in notes]
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.relative_to(out)})" for p in figures]
    lines += ["", "## Timing", "", f"Total {payload['timing']['total_s']:.0f} s; training per "
              "predictor: " + ", ".join(f"`{k}` {v:.0f} s"
                                        for k, v in payload["timing"]["train_s"].items()),
              "", "Raw numbers: `results.json`.", ""]
    return "\n".join(lines)


_DIFFERENCES = [
    "- **Simulator.** Our MuJoCo pendulum follows SPEC §6: the gear decoration is massless "
    "and the motor side is an on-axis rotor of 0.053 kg m² (the reference simulator's "
    "effective value) without the reference's off-axis centre of mass, the joint stop is "
    "stiffer (overshoot of a few % instead of ≈ 18°), and the data start from "
    "dq0 ~ U(−10, 10) rather than a constant 10 rad/s. The absolute errors therefore differ "
    "from the paper's (our data are a different system); compare orderings and ratios.",
    "- **Heavy tails.** A 2.5 s open-loop rollout of a pendulum that swings over the top is "
    "chaotic: a few windows whose predicted trajectory falls on the other side of the "
    "upright position carry most of the mean error (std ≫ mean for every model). The "
    "median, p90 and paired win rates above show the typical window.",
    "- **`hd_l`.** In the paper HD_l (0.626) is no better than `const_l` (0.588). On our data "
    "HD_l, with its 32-unit GRU, clearly improves on `const_l`: the history tells it whether "
    "the gears are engaged, and one parameter vector per window already captures much of "
    "the backlash effect over 2.5 s.",
    "- **`hd_s` and `const_s`.** Single-step fits are selected, like every model, by the "
    "long-horizon validation error; `hd_s` still diverges on long rollouts, as in the paper.",
]

_QUICK_NOTE = (
    "- **Quick preset.** 8000 optimisation steps per long-horizon network model instead of "
    "2000 epochs (≈ 550 000 steps), a cosine learning-rate decay from 5e-3, and a 16-unit "
    "GRU in HyperPM instead of the paper's 4, chosen on the validation split (GRU 4: "
    "validation error 0.65 after 8000 steps, 0.55 after 16 000; GRU 16: 0.39; `hd_l`: "
    "0.58–0.60). Everything else follows the paper's tables (`--preset paper`).")


def _mpc_section(payload: dict) -> str:
    """Table 1's MPC columns, ours beside the paper's, and the checks of the issue."""
    mpc, cfg = payload["mpc"], payload["mpc_settings"]

    def pct(v):
        return "–" if v is None else f"{100 * v:.0f}"

    rows = ["## Swing-up MPC (Table 1, MPC columns)", "",
            f"{cfg['n_episodes']} episodes of {cfg['episode_s']:g} s from q0 ~ U(−π/2, π/2), "
            f"dq0 ~ U(−0.5, 0.5) (seed {cfg['seed']}, the same for every controller), plant: "
            f"the MuJoCo pendulum with ±{cfg['backlash_deg']:g}° backlash. Real-time "
            f"iteration (one Gauss–Newton SQP step + HPIPM per 0.01 s) with N = "
            f"{cfg['n_nodes']} nodes × {cfg['dt']:g} s, |τ| ≤ {cfg['tau_max']:g}"
            + (" (soft from node 2 on, slack penalty {:g}·s + {:g}·s²; unconverged QPs "
               "retried in HPIPM's robust mode)".format(*cfg["soft_torque"])
               if cfg.get("soft_torque") else " (hard at every node)") + ", Q = "
            f"diag{tuple(cfg['q'])}, R = {cfg['r']:g}, terminal {cfg['terminal_scale']:g}·Q, "
            "angle error wrapped"
            + (", stage costs weighted by dt in the OCP (Σ dt·ℓ_k + ℓ_N)"
               if cfg.get("integral_cost") else "") + ". Cost = Σ dt·ℓ over the 10 s "
            "(mean ± std over all episodes); success = final stage cost < "
            f"{cfg['success_threshold']:g}; solver failures = episodes with at least one failed "
            "solve (the shifted previous plan is applied then) and the fraction of failed "
            "steps. Times are medians (p95) per control step on this machine.", "",
            "| controller | cost | success [%] | solver failure [% episodes] | failed steps "
            "[%] | solve [ms] | inference [ms] | paper cost | paper success [%] | paper "
            "failure [%] |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for name, m in mpc.items():
        paper = PAPER_TABLE1.get(name, {})
        rows.append(
            f"| `{name}` | {m['cost_mean']:.2f} ± {m['cost_std']:.2f} | "
            f"{pct(m['success_rate'])} | {pct(m['solver_failure_rate'])} | "
            f"{100 * m['failed_step_fraction']:.1f} | {m['solve_ms_median']:.2f} "
            f"({m['solve_ms_p95']:.1f}) | {m['inference_ms_median']:.3f} | "
            f"{paper.get('cost') or '–'} | {pct(paper.get('success'))} | "
            f"{pct(paper.get('failures'))} |")
    rows += ["", "Checks (issue targets):", ""]
    h = mpc.get("hyperpm")
    if h:
        ok = h["success_rate"] >= 0.9 and h["solver_failure_rate"] <= 0.05
        rows.append(f"- `hyperpm` success {pct(h['success_rate'])} % (target ≥ 90) with "
                    f"solver failures in {pct(h['solver_failure_rate'])} % of episodes "
                    "(target ≤ 5): " + ("met" if ok else "**not met**"))
    for name in ("const_s", "const_l", "hd_l", "oracle"):
        if name in mpc:
            v = mpc[name]["success_rate"]
            rows.append(f"- `{name}` success {pct(v)} % (target ≤ 20): "
                        + ("met" if v <= 0.2 else "**not met**"))
    rows += ["", _mpc_findings(mpc), "", _MPC_NOTES]
    return "\n".join(rows)


def _mpc_findings(mpc: dict) -> str:
    """What the closed-loop numbers say, written from the numbers themselves."""
    order = sorted(mpc, key=lambda n: (-mpc[n]["success_rate"], mpc[n]["cost_mean"]))
    text = ("Ranking by success rate (then cost): "
            + " > ".join(f"`{n}` ({100 * mpc[n]['success_rate']:.0f} %)" for n in order) + ".")
    history = [n for n in ("hd_l", "hyperpm", "hyperpm_eac") if n in mpc]
    constant = [n for n in ("const_s", "const_l", "hd_s") if n in mpc]
    if history and constant:
        best_const = max(mpc[n]["success_rate"] for n in constant)
        worst_hist = min(mpc[n]["success_rate"] for n in history)
        if worst_hist > best_const:
            text += (" Every history-reading model trained on the long horizon (" + ", ".join(
                f"`{n}`" for n in history) + ") swings up more often "
                "than every constant or single-step-trained model (" + ", ".join(
                    f"`{n}`" for n in constant) + "): the backlash, which only the history "
                "reveals, is what makes those fail, as in the paper.")
    if "hyperpm" in mpc:
        better = [n for n in mpc if n != "hyperpm"
                  and mpc[n]["success_rate"] > mpc["hyperpm"]["success_rate"]]
        if better:
            text += (" **Not reproduced: HyperPM is not the best controller here** ("
                     + ", ".join(f"`{n}`" for n in better) + " swing up more often). This "
                     "matches our prediction results, where `hd_l` is far better than in "
                     "the paper and the ablation without planned controls is as good as "
                     "HyperPM. Much of the reason, tested separately (notes below): the MPC's "
                     "saturated bang-bang torque plans are unlike the training data's smooth "
                     "random B-spline torques.")
    baselines = [n for n in ("const_s", "const_l", "hd_l") if n in mpc
                 and mpc[n]["success_rate"] > 0.2]
    if baselines:
        text += (" **Not reproduced: the baselines swing up too** (" + ", ".join(
            f"`{n}` {100 * mpc[n]['success_rate']:.0f} %" for n in baselines)
            + "; the paper: 0 %). With the soft torque bound and the QP retry (notes below) "
            "the real-time MPC's feedback at 100 Hz evidently makes up for the backlash a "
            "constant model cannot see. With the paper's hard torque bound "
            "(`--hard-torque-bound`) the QPs fail in most episodes of every controller and "
            "every success rate drops, HyperPM's included, without the paper's separation "
            "either (docs/decisions.md).")
        if "hyperpm" in mpc:
            h = mpc["hyperpm"]["cost_mean"]
            text += (" The models differ in cost instead: `hyperpm` " + f"{h:.1f}, "
                     + ", ".join(f"`{n}` {mpc[n]['cost_mean']:.1f}" for n in mpc
                                 if n != "hyperpm") + ".")
    if "oracle" in mpc and mpc["oracle"]["success_rate"] <= 0.2:
        text += (" The oracle fails as in the paper: gr = 0 held over the whole horizon "
                 "tells the MPC it has no torque for 3.5 s whenever the gears are apart, "
                 "and full torque for 3.5 s when they touch.")
    return text


_MPC_NOTES = (
    "How this differs from the paper's MPC experiment and why:\n\n"
    "- **Stage costs weighted by dt.** The issue gives ℓ = eᵀQe + uᵀRu and ℓ_N = 10·eᵀQe. "
    "Summed without dt over 350 nodes the stage costs outweigh the terminal cost 35:1 and "
    "the real-time MPC settles into a local optimum that leans the pendulum against the "
    "torque limit instead of swinging it up: with the *true* dynamics (no-backlash plant, "
    "its own identified model) only 2–4 of 6 test episodes swung up. Weighting ℓ_k by dt "
    "(the discretised ∫ℓ dt + ℓ_N, which is what acados does in the reference code) swung "
    "up 6 of 6. The reported cost is Σ dt·ℓ either way.\n"
    "- **Soft torque bound, QP retry (our solver, not the paper's).** With the hard bound "
    "|τ| ≤ 1 at every node the QPs fail in the middle of a swing-up, while the torque plan "
    "is saturated for long stretches: the linearised upright dynamics grow by ≈ e^(5.4·3.5) "
    "over the 3.5 s horizon and, with the torque on its bound, nothing in the QP can hold "
    "them, so its exact solution explodes late in the horizon and HPIPM stops at its "
    "iteration limit (solver failures in 90–100 % of the episodes of every controller; "
    "taking those points as steps made it worse). We soften the bound from node 2 on (slack "
    "penalty 100·s + 100·s², OCP `soft_states`; node 1, the torque applied next, and the "
    "terminal node stay hard), retry a QP that does not converge in HPIPM's `speed` mode "
    "once in its `robust` mode, and take an iteration-limited QP step whose relative KKT "
    "residual, checked by us, is ≤ 1e-6. On the QPs that still failed with the soft bound, "
    "`robust` converged in ≤ 33 iterations to the solution IPOPT finds. This removes the "
    "failures and makes every model better at the swing-up, the baselines included. "
    "`hypermpc control pendulum --hard-torque-bound` runs the paper's formulation (with the "
    "retry). The reference stopped an episode at the first failure.\n"
    "- **Real time.** The median solve (4–7 ms) fits the 10 ms control period, the p95 "
    "(10–21 ms) does not: ≈ 5 % of the QPs take 25–100 HPIPM iterations (≈ 0.7 ms each at "
    "N = 350 on this CPU, after ≈ 0.8 ms per call). The simulation waits for the solver; on "
    "hardware an iteration budget per step or a shorter horizon would be needed.\n"
    "- **QP accuracy.** Until 2026-12-15 HPIPM ran in its `speed_abs` mode, which checks "
    "only the complementarity: on these QPs it reported success for steps whose stationarity "
    "residual was far from zero (regression test `test_default_qp_settings_solve_the_swing_"
    "up_qps`). HPIPM's `speed` mode (all KKT residuals, relative tolerances) is the "
    "default now; its solves take ≈ 1.5–2× as long.\n"
    "- **Terminal weight.** The paper (and the issue) give ℓ_N = 10·eᵀQe, the reference code "
    "used 350·eᵀQe. With 350 and the hard torque bound, `const_s`, `const_l`, `hd_s`, "
    "`hd_l` and `hyperpm` of the quick runs swung up in 14–19 of 20 episodes (measured "
    "once, `hypermpc control pendulum --model RUN --out DIR --terminal-scale 350 "
    "--hard-torque-bound`): the paper's 0 % for the baselines is not a property of the "
    "models alone. We keep the paper's 10.\n"
    "- **Training torques (beyond the paper).** The MPC's plans are bang-bang (±1 N m ≈ 98 % "
    "of the first 3 s, switching every 0.04–0.15 s); the training torques are smooth "
    "splines. With the hard torque bound, 120 episodes of random bang-bang torques appended "
    "to the same 360 (`hypermpc generate pendulum --episodes 360 --bang-bang-episodes 120`, "
    "quick preset, measured once on these 20 swing-up episodes) lifted `hyperpm` from 50 % "
    "to 100 % (cost 25.2 ± 10.4), `hyperpm_eac` 95 %, `hd_l` 80 %, `const_l` 25 % "
    "(README, docs/decisions.md).\n"
    "- **Oracle.** `const_l` trained on no-backlash data (generated here), gr = 0 while the "
    "simulator reports the gears apart, held over the horizon (reference §3.6).\n"
    "- **`res`** has no MPC column in the paper and is not run.")


def _checks(pred: dict) -> list[str]:
    def err(name):
        return pred[name]["error_mean"] if name in pred else float("nan")

    out = []
    h, cl, hd = err("hyperpm"), err("const_l"), err("hd_l")
    out.append(f"- `hyperpm` / `const_l` = {h / cl:.3f} (target ≤ 0.8; paper 0.760): "
               + ("met" if h <= 0.8 * cl else "**not met**"))
    out.append(f"- `hyperpm` < `hd_l`: {h:.4g} vs {hd:.4g} (paper 0.447 vs 0.626): "
               + ("met" if h < hd else "**not met**"))
    paper_order = ["hyperpm", "hyperpm_eac", "const_l", "res", "hd_l", "const_s", "hd_s"]
    ours = sorted([n for n in paper_order if n in pred], key=err)
    out.append("- paper's ordering (best first): " + " < ".join(f"`{n}`" for n in paper_order))
    out.append("- our ordering (best first): " + " < ".join(f"`{n}`" for n in ours))
    return out


def load_results(out_dir: str | Path) -> dict:
    return json.loads((Path(out_dir) / "results.json").read_text())
