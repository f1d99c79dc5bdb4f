"""Figures (PNG) for prediction experiments. Plotting lives at the edge: the arrays come in
from the evaluation, files go out."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_rollouts", "plot_parameter_trajectories", "plot_learning_curves",
           "plot_load_transfer"]

_STYLE = {"truth": dict(color="black", lw=2.2, label="truth")}


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    return path


def plot_rollouts(path: Path, t: np.ndarray, truth: np.ndarray,
                  predictions: Mapping[str, np.ndarray], state_labels: Sequence[str],
                  window_labels: Sequence[str], ylims: Sequence[tuple[float, float]] | None = None
                  ) -> Path:
    """Several test windows: every model's rollout against the truth.

    Args:
        t: ``[H]`` time from the window start (s).
        truth: ``[W, H, nx]`` true states of ``W`` windows.
        predictions: model name -> ``[W, H, nx]`` predicted states.
        state_labels: y-axis labels per state.
        window_labels: a title per window.
        ylims: optional y-limits per state (diverging baselines would hide the rest).
    """
    n_win, nx = truth.shape[0], truth.shape[2]
    fig, axes = plt.subplots(nx, n_win, figsize=(4.2 * n_win, 2.6 * nx), squeeze=False,
                             sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for w in range(n_win):
        for s in range(nx):
            ax = axes[s, w]
            ax.plot(t, truth[w, :, s], **_STYLE["truth"])
            for k, (name, pred) in enumerate(predictions.items()):
                ax.plot(t, pred[w, :, s], color=colors[k % len(colors)], lw=1.2, label=name,
                        ls="--" if name.startswith("hyperpm") else "-")
            if ylims is not None:
                lo, hi = ylims[s]
                ax.set_ylim(lo, hi)
            if w == 0:
                ax.set_ylabel(state_labels[s])
            if s == 0:
                ax.set_title(window_labels[w], fontsize=9)
            if s == nx - 1:
                ax.set_xlabel("time in horizon [s]")
            ax.grid(alpha=0.3)
    axes[0, -1].legend(fontsize=7, loc="best")
    fig.suptitle("Long-horizon predictions on test windows")
    return _save(fig, path)


def plot_parameter_trajectories(path: Path, t: np.ndarray, theta: np.ndarray,
                                parameter_names: Sequence[str], hidden: np.ndarray | None,
                                hidden_label: str, theta_const: np.ndarray,
                                window_labels: Sequence[str],
                                show: Sequence[int] | None = None,
                                title: str = "HyperPM parameter trajectories vs the "
                                "simulator's hidden backlash state",
                                hidden_limits: tuple[float, float] | None = (-0.05, 1.05),
                                needed: np.ndarray | None = None, needed_label: str = "",
                                needed_quantile: float | None = None,
                                label: str = "HyperPM") -> Path:
    """HyperPM's predicted parameter trajectories next to a hidden simulator signal.

    Args:
        t: ``[H]`` times (s).
        theta: ``[W, H, P]`` predicted parameters.
        parameter_names: names per parameter.
        hidden: ``[W, H]`` the simulator's hidden state (e.g. gears in contact, 0/1).
        hidden_label: its axis label.
        theta_const: ``[P]`` θ_const (dashed reference line).
        show: indices of the parameters to plot (default: all).
        title: figure title.
        hidden_limits: y-limits of the hidden signal's row (None: automatic, e.g. for a
            measured signal such as the longitudinal acceleration).
        needed: optional ``[W, H, P]`` the parameter values the model would need (NaN where
            not known), drawn over each parameter's row; with it ``hidden`` may be None
            (no hidden row).
        needed_label: its legend entry.
        needed_quantile: limit each row's y-axis to the ``q … 1 − q`` quantiles of the needed
            values (and the whole predicted trajectory), so that an impulse (a rope snapping
            taut) does not flatten the rest; the title says so. None: automatic limits.
        label: the predictor's legend entry.
    """
    show = list(range(theta.shape[2])) if show is None else list(show)
    n_win, extra = theta.shape[0], hidden is not None
    n_rows = len(show) + extra
    fig, axes = plt.subplots(n_rows, n_win, figsize=(4.2 * n_win, 2.2 * n_rows + 0.4),
                             squeeze=False, sharex=True)
    for w in range(n_win):
        for r, p in enumerate(show):
            ax = axes[r, w]
            if needed is not None and np.isfinite(needed[w, :, p]).any():
                ax.plot(t, needed[w, :, p], color="black", lw=1.0, alpha=0.7,
                        label=needed_label)
            ax.plot(t, theta[w, :, p], color="tab:red", lw=1.6, label=label)
            ax.axhline(theta_const[p], color="tab:blue", ls="--", lw=1, label="θ_const")
            if needed_quantile is not None and np.isfinite(needed[w, :, p]).any():
                lo, hi = np.nanquantile(needed[w, :, p], [needed_quantile, 1 - needed_quantile])
                lo, hi = (min(lo, theta[w, :, p].min(), theta_const[p]),
                          max(hi, theta[w, :, p].max(), theta_const[p]))
                pad = 0.15 * (hi - lo) + 1e-9
                ax.set_ylim(lo - pad, hi + pad)
            if w == 0:
                ax.set_ylabel(parameter_names[p])
            if r == 0:
                ax.set_title(window_labels[w], fontsize=9)
            ax.grid(alpha=0.3)
            if r == len(show) - 1 and not extra:
                ax.set_xlabel("time in horizon [s]")
        if not extra:
            continue
        ax = axes[-1, w]
        ax.fill_between(t, 0, hidden[w], step="post", color="tab:gray", alpha=0.5)
        if hidden_limits is not None:
            ax.set_ylim(*hidden_limits)
        ax.set_xlabel("time in horizon [s]")
        if w == 0:
            ax.set_ylabel(hidden_label)
    axes[0, -1].legend(fontsize=7)
    if needed_quantile is not None:
        title += (f"\n(y-axes: {100 * needed_quantile:g}–{100 - 100 * needed_quantile:g} % of "
                  "the needed values; taller impulses run off the axes)")
    fig.suptitle(title)
    return _save(fig, path)


def plot_learning_curves(path: Path, histories: Mapping[str, Sequence[Mapping]],
                         keys: Sequence[tuple[str, str]] = (("train_loss", "train loss"),
                                                            ("val_error", "validation error")),
                         title: str = "Learning curves") -> Path:
    """Per-epoch curves of several runs (``history.json`` records), one panel per key.

    Args:
        histories: run name -> list of epoch records (dicts with ``epoch`` and the keys).
        keys: ``(record key, axis label)`` per panel; log-scaled y axes.
    """
    fig, axes = plt.subplots(1, len(keys), figsize=(5.2 * len(keys), 3.6), squeeze=False)
    for ax, (key, label) in zip(axes[0], keys, strict=True):
        for name, records in histories.items():
            epochs = [r["epoch"] + 1 for r in records if key in r]
            values = [r[key] for r in records if key in r]
            ax.plot(epochs, values, lw=1.2, label=name,
                    ls="--" if name.startswith("hyperpm") else "-")
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    axes[0, -1].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def plot_load_transfer(path: Path, runs: Sequence[Mapping[str, np.ndarray]],
                       constant: float, run_labels: Sequence[str],
                       labels: Mapping[str, str],
                       lead_correlation: np.ndarray | None = None, dt: float = 0.01) -> Path:
    """Front-axle normal force over whole test runs: HyperPM, the physical model, constant.

    Left column: the forces in newtons. Right column: HyperPM's and the physical force
    standardised (zero mean, unit std per run), so that their shapes can be compared even
    when HyperPM's variation is much smaller than the physical one.

    Args:
        runs: per run a mapping with ``t`` ``[M]`` (s) and ``[M]`` forces [N] at those
            times: ``hyperpm``, ``physical`` and optionally ``reference`` (e.g. the physical
            model with an assumed CG height).
        constant: the constant model's F_zf [N] (flat line).
        run_labels: a title per run.
        labels: legend text for ``hyperpm``, ``physical``, ``reference``, ``constant``.
        lead_correlation: optional ``[H]`` correlation of HyperPM's and the physical F_zf
            at each lead of the horizon (an extra panel).
        dt: sample time [s] for the lead axis.
    """
    rows = len(runs) + (lead_correlation is not None)
    fig = plt.figure(figsize=(15, 2.7 * rows))
    grid = fig.add_gridspec(rows, 3)
    for row, (run, title) in enumerate(zip(runs, run_labels, strict=True)):
        ax = fig.add_subplot(grid[row, :2])
        ax.plot(run["t"], run["physical"], color="black", lw=1.4, label=labels["physical"])
        if "reference" in run:
            ax.plot(run["t"], run["reference"], color="gray", lw=1.0, ls=":",
                    label=labels["reference"])
        ax.plot(run["t"], run["hyperpm"], color="tab:red", lw=1.2, label=labels["hyperpm"])
        ax.axhline(constant, color="tab:blue", lw=1.2, label=labels["constant"])
        ax.set_title(f"{title}: F_zf [N]", fontsize=9)
        ax.set_ylabel("F_zf [N]")
        ax.grid(alpha=0.3)
        if row == 0:
            ax.legend(fontsize=7, loc="upper right", ncol=2)
        if row == len(runs) - 1:
            ax.set_xlabel("time in run [s]")
        ax = fig.add_subplot(grid[row, 2])
        ref = run.get("reference", run["physical"])
        for key, value, color in (("physical", ref, "black"), ("hyperpm", run["hyperpm"],
                                                              "tab:red")):
            std = np.std(value)
            ax.plot(run["t"], (value - np.mean(value)) / (std if std > 0 else 1.0),
                    color=color, lw=1.0, label=key)
        ax.set_title(f"{title}: standardised", fontsize=9)
        ax.grid(alpha=0.3)
        if row == 0:
            ax.legend(fontsize=7, loc="upper right")
        if row == len(runs) - 1:
            ax.set_xlabel("time in run [s]")
    if lead_correlation is not None:
        ax = fig.add_subplot(grid[-1, :])
        ax.plot(np.arange(len(lead_correlation)) * dt, lead_correlation, color="tab:red")
        ax.axhline(0, color="gray", lw=0.8)
        ax.set_xlabel("lead in the prediction horizon [s]")
        ax.set_ylabel("Pearson r")
        ax.set_title("correlation of HyperPM's and the physical F_zf by lead (all test "
                     "windows)", fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle("Front-axle normal force on the test runs (load transfer)")
    fig.tight_layout()
    return _save(fig, path)


def plot_cost_by_round(path: Path, rounds: Sequence[Mapping], controllers: Sequence[str],
                       title: str = "Held-out closed-loop cost by round",
                       spread: str = "episodes") -> Path:
    """``hypermpc improve``'s rounds, one line per controller (``improve.json``'s
    ``rounds``): the held-out cost and, where measured, the error on the held-out closed
    loop's own data, each relative to the controller's round 0 (band: ± std over
    ``spread``, the episodes or the training seeds of ``improve --seeds``), and the success
    rate."""
    fig, (ax, ax_err, ax_ok) = plt.subplots(1, 3, figsize=(14.0, 3.8))
    for name in controllers:
        held = [(r["round"], r["held_out"][name]) for r in rounds if name in r["held_out"]]
        if not held:
            continue
        x = np.array([k for k, _ in held])
        mean = np.array([h["cost_mean"] for _, h in held], dtype=float)
        std = np.array([h.get("cost_std") or 0.0 for _, h in held], dtype=float)
        line, = ax.plot(x, 100 * mean / mean[0], marker="o", lw=1.4, label=name)
        ax.fill_between(x, 100 * (mean - std) / mean[0], 100 * (mean + std) / mean[0],
                        color=line.get_color(), alpha=0.15)
        errors = [(r["round"], r["closed_loop"][name]) for r in rounds
                  if name in r.get("closed_loop", {})]
        if errors:
            xe = np.array([k for k, _ in errors])
            e = np.array([v["error_mean"] for _, v in errors], dtype=float)
            es = np.array([v.get("error_std") or 0.0 for _, v in errors], dtype=float)
            ax_err.plot(xe, 100 * e / e[0], marker="o", lw=1.4, color=line.get_color(),
                        label=name)
            ax_err.fill_between(xe, 100 * (e - es) / e[0], 100 * (e + es) / e[0],
                                color=line.get_color(), alpha=0.15)
        ax_ok.plot(x, [100 * h["success_rate"] for _, h in held], marker="o", lw=1.4,
                   color=line.get_color(), label=name)
    for a, label in ((ax, f"held-out cost [% of round 0] (± std over {spread})"),
                     (ax_err, "closed-loop prediction error [% of round 0]"),
                     (ax_ok, "success [%]")):
        a.set_xlabel("round (0: the reproduce run's weights)")
        a.set_ylabel(label, fontsize=8)
        a.xaxis.get_major_locator().set_params(integer=True)
        a.grid(alpha=0.3)
    ax.axhline(90, color="0.4", ls=":", lw=1.0, label="10 % below round 0")
    ax.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)
