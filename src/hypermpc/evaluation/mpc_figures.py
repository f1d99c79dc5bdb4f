"""Figures (PNG) for closed-loop MPC experiments: trajectories per controller, parameters."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from hypermpc.evaluation.figures import _save, plt

__all__ = ["plot_closed_loop", "plot_closed_loop_parameters", "plot_paths_3d"]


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
                                state_label: str = "", rows: Sequence[int] | None = None,
                                needed: np.ndarray | None = None,
                                needed_label: str = "") -> Path:
    """The parameters a predictor gave the MPC during one closed-loop episode.

    Args:
        t: ``[T]`` time, s.
        theta: ``[T, P]`` θ of the first MPC interval at each step.
        theta_const: ``[P]`` the predictor's constant parameters (dashed).
        names: parameter names.
        shade: ``[T]`` 0/1 flag shaded where 0 (e.g. gears out of contact).
        states: optional ``[T, n]``; column 0 is plotted on top (e.g. the angle).
        state_label: its axis label.
        rows: the parameters plotted (default all).
        needed: optional ``[T, P]`` the θ the model would have needed (NaN where unknown),
            drawn under the predicted one.
        needed_label: its legend entry.
    """
    rows = list(range(theta.shape[1])) if rows is None else list(rows)
    extra = states is not None
    n = len(rows) + extra
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.5 * n + 0.5), sharex=True, squeeze=False)
    axes = axes[:, 0]
    if extra:
        axes[0].plot(t, states[:, 0], color="black", lw=1.2)
        axes[0].set_ylabel(state_label)
    for row, p in enumerate(rows):
        ax = axes[row + extra]
        if needed is not None and np.isfinite(needed[:, p]).any():
            ax.plot(t, needed[:, p], color="black", lw=0.9, alpha=0.6, label=needed_label)
        ax.plot(t, theta[:, p], lw=1.3, label="predicted")
        ax.axhline(float(theta_const[p]), color="gray", ls="--", lw=1, label="θ_const")
        ax.set_ylabel(names[p])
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


def plot_paths_3d(path: Path, reference: np.ndarray,
                  paths: Mapping[str, tuple[np.ndarray, np.ndarray | None]],
                  title: str = "") -> Path:
    """Tracked paths in 3-D: the reference and, per controller, the vehicle's path (solid)
    and optionally a carried body's (dotted, e.g. a suspended payload).

    Args:
        reference: ``[T, 3]`` reference positions, m.
        paths: controller -> (``[T, 3]`` vehicle positions, ``[T, 3]`` payload or None).
    """
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*reference.T, color="black", ls="--", lw=1.2, label="reference")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (name, (vehicle, payload)) in enumerate(paths.items()):
        color = colors[k % len(colors)]
        ax.plot(*vehicle.T, color=color, lw=1.3, label=name)
        if payload is not None:
            ax.plot(*payload.T, color=color, lw=0.9, ls=":", label=f"{name} payload")
    points = np.concatenate([reference] + [np.concatenate([v] + ([] if p is None else [p]))
                                           for v, p in paths.values()])
    points = points[np.isfinite(points).all(axis=1)]
    if len(points):  # equal scale on every axis: a 1 m rope looks 1 m long
        low, high = points.min(axis=0), points.max(axis=0)
        half = max(float((high - low).max()) / 2, 0.5)
        for centre, set_lim in zip((low + high) / 2, (ax.set_xlim, ax.set_ylim, ax.set_zlim),
                                   strict=True):
            set_lim(centre - half, centre + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=8, loc="upper left")
    if title:
        ax.set_title(title, fontsize=9, loc="left")
    fig.tight_layout()
    return _save(fig, path)
