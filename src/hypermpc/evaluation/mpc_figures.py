"""Figures (PNG) for closed-loop MPC experiments: trajectories per controller, parameters."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from hypermpc.evaluation.figures import _save, plt

__all__ = ["plot_closed_loop", "plot_closed_loop_parameters"]


def plot_closed_loop(path: Path, t: np.ndarray, trajectories: Mapping[str, Sequence[np.ndarray]],
                     channels: Sequence[tuple[int, str]], episode_labels: Sequence[str],
                     target: Sequence[float | None] | None = None,
                     target_period: Sequence[float | None] | None = None) -> Path:
    """Closed-loop trajectories of several controllers from the same initial states.

    Args:
        t: ``[T]`` time, s.
        trajectories: controller -> one ``[T, n]`` array per episode.
        channels: ``(column, label)`` of each plotted column (one subplot column each).
        episode_labels: one title per episode (rows).
        target: per channel, a horizontal reference line (or None).
        target_period: per channel, repeat the reference line every this much within the
            plotted range (e.g. 2π for an unwrapped angle), or None.
    """
    n_rows, n_cols = len(episode_labels), len(channels)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(5.2 * n_cols, 2.6 * n_rows),
                             squeeze=False, sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for row, label in enumerate(episode_labels):
        for col, (index, ylabel) in enumerate(channels):
            ax = axes[row, col]
            for k, (name, runs) in enumerate(trajectories.items()):
                ax.plot(t, runs[row][:, index], color=colors[k % len(colors)], lw=1.3,
                        label=name)
            if target is not None and target[col] is not None:
                period = None if target_period is None else target_period[col]
                lines = [target[col]]
                if period:
                    low, high = ax.get_ylim()
                    k = np.arange(np.ceil((low - target[col]) / period),
                                  np.floor((high - target[col]) / period) + 1)
                    lines = target[col] + k * period
                    ax.set_ylim(low, high)
                for y in lines:
                    ax.axhline(y, color="black", ls=":", lw=1)
            ax.set_ylabel(ylabel)
            if col == 0:
                ax.set_title(label, fontsize=9, loc="left")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, -1].legend(fontsize=8, loc="upper right", ncol=2)
    fig.tight_layout()
    return _save(fig, path)


def plot_closed_loop_parameters(path: Path, t: np.ndarray, theta: np.ndarray,
                                theta_const: np.ndarray, names: Sequence[str],
                                shade: np.ndarray | None = None, shade_label: str = "",
                                states: np.ndarray | None = None, title: str = "",
                                state_label: str = "") -> Path:
    """The parameters a predictor gave the MPC during one closed-loop episode.

    Args:
        t: ``[T]`` time, s.
        theta: ``[T, P]`` θ of the first MPC interval at each step.
        theta_const: ``[P]`` the predictor's constant parameters (dashed).
        names: parameter names.
        shade: ``[T]`` 0/1 flag shaded where 0 (e.g. gears out of contact).
        states: optional ``[T, n]``; column 0 is plotted on top (e.g. the angle).
        state_label: its axis label.
    """
    extra = states is not None
    n = theta.shape[1] + extra
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.5 * n + 0.5), sharex=True, squeeze=False)
    axes = axes[:, 0]
    if extra:
        axes[0].plot(t, states[:, 0], color="black", lw=1.2)
        axes[0].set_ylabel(state_label)
    for p, name in enumerate(names):
        ax = axes[p + extra]
        ax.plot(t, theta[:, p], lw=1.3, label="predicted")
        ax.axhline(float(theta_const[p]), color="gray", ls="--", lw=1, label="θ_const")
        ax.set_ylabel(name)
    if shade is not None:
        free = np.asarray(shade) < 0.5
        for ax in axes:
            ymin, ymax = ax.get_ylim()
            ax.fill_between(t, ymin, ymax, where=free, color="tab:red", alpha=0.12, lw=0,
                            label=shade_label if ax is axes[-1] else None)
            ax.set_ylim(ymin, ymax)
    axes[-1].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    if title:
        axes[0].set_title(title, fontsize=9, loc="left")
    fig.tight_layout()
    return _save(fig, path)
