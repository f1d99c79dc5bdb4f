"""Figures (PNG) for prediction experiments. Plotting lives at the edge: the arrays come in
from the evaluation, files go out."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_rollouts", "plot_parameter_trajectories"]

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
                                parameter_names: Sequence[str], hidden: np.ndarray,
                                hidden_label: str, theta_const: np.ndarray,
                                window_labels: Sequence[str],
                                show: Sequence[int] | None = None) -> Path:
    """HyperPM's predicted parameter trajectories next to a hidden simulator signal.

    Args:
        t: ``[H]`` times (s).
        theta: ``[W, H, P]`` predicted parameters.
        parameter_names: names per parameter.
        hidden: ``[W, H]`` the simulator's hidden state (e.g. gears in contact, 0/1).
        hidden_label: its axis label.
        theta_const: ``[P]`` θ_const (dashed reference line).
        show: indices of the parameters to plot (default: all).
    """
    show = list(range(theta.shape[2])) if show is None else list(show)
    n_win = theta.shape[0]
    fig, axes = plt.subplots(len(show) + 1, n_win, figsize=(4.2 * n_win, 2.2 * (len(show) + 1)),
                             squeeze=False, sharex=True)
    for w in range(n_win):
        for r, p in enumerate(show):
            ax = axes[r, w]
            ax.plot(t, theta[w, :, p], color="tab:red", lw=1.6, label="HyperPM")
            ax.axhline(theta_const[p], color="tab:blue", ls="--", lw=1, label="θ_const")
            if w == 0:
                ax.set_ylabel(parameter_names[p])
            if r == 0:
                ax.set_title(window_labels[w], fontsize=9)
            ax.grid(alpha=0.3)
        ax = axes[-1, w]
        ax.fill_between(t, 0, hidden[w], step="post", color="tab:gray", alpha=0.5)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("time in horizon [s]")
        if w == 0:
            ax.set_ylabel(hidden_label)
    axes[0, -1].legend(fontsize=7)
    fig.suptitle("HyperPM parameter trajectories vs the simulator's hidden backlash state")
    return _save(fig, path)
