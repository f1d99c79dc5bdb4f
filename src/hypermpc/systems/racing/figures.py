"""Figures of the racing plant: its tyres against the identified curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hypermpc.systems.racing.plant import (
    FIT_SLIP_RANGE,
    CarConfig,
    fit_tyre,
    identified_mu_y,
    static_tyre_load,
)

__all__ = ["tyre_fit_figure", "race_lines_figure"]


def tyre_fit_figure(path: Path, config: CarConfig | None = None) -> Path:
    """Pure lateral friction ``μ_y(α)`` of the identified model and of the plant, per axle:
    the plant at the static load and at ±30 % of it (its load sensitivity, which the
    identified model does not have). Writes ``path`` (PNG) and returns it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    config = config or CarConfig()
    alpha = np.linspace(0.0, 1.2 * FIT_SLIP_RANGE, 241)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    for ax, axle in zip(axes, ("front", "rear"), strict=True):
        fit = fit_tyre(axle)
        ax.plot(np.degrees(alpha), identified_mu_y(axle, alpha), "k", lw=2.5,
                label="identified (MPC model)")
        ax.plot(np.degrees(alpha), fit.mu_y(alpha), "C1--", lw=1.8,
                label="plant, static load")
        fz = static_tyre_load(axle, config.l_r)
        for scale, style in ((0.7, "C0:"), (1.3, "C3:")):
            # slipx: the peak force scales as F_z^(1 − k_mu), B fixed at the static load
            mu = fit.mu_y(alpha) * scale ** (-config.k_mu)
            ax.plot(np.degrees(alpha), mu, style, lw=1.4,
                    label=f"plant, {scale:.0%} of {fz:.1f} N")
        ax.axvline(np.degrees(FIT_SLIP_RANGE), color="0.6", lw=0.8)
        ax.set(title=f"{axle} tyre", xlabel="slip angle α [deg]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("lateral friction μ_y [-]")
    axes[1].legend(fontsize=8, loc="lower right")
    fig.suptitle("Racing plant tyres (slipx MF-lite) fitted to the identified curves "
                 "(grey line: end of the fitted range)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def race_lines_figure(path: Path, track, lines: dict) -> Path:
    """The driven lines of one race episode per controller on the track, coloured by speed.

    Args:
        track: the :class:`~hypermpc.systems.racing.track.Track` raced on.
        lines: controller → ``[T, 8]`` Frenet states of its episode.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, axes = plt.subplots(1, len(lines), figsize=(4.6 * len(lines), 4.4), squeeze=False)
    left = track.to_cartesian(track.s, track.width_left)
    right = track.to_cartesian(track.s, -track.width_right)
    speeds = np.concatenate([states[:, 3] for states in lines.values()])
    norm = plt.Normalize(float(speeds.min()), float(speeds.max()))
    for ax, (name, states) in zip(axes[0], lines.items(), strict=True):
        for bound in (left, right):
            ax.plot(np.append(bound[0], bound[0][0]), np.append(bound[1], bound[1][0]),
                    color="0.3", lw=1.0)
        x, y, _ = track.to_cartesian(states[:, 0], states[:, 1])
        points = np.stack([x, y], axis=-1)[:, None]
        segments = LineCollection(np.concatenate([points[:-1], points[1:]], axis=1),
                                  cmap="viridis", norm=norm, lw=2.0)
        segments.set_array(states[:-1, 3])
        ax.add_collection(segments)
        ax.set(title=name, aspect="equal", xlabel="x [m]", ylabel="y [m]")
    fig.colorbar(segments, ax=axes[0].tolist(), label="v_x [m/s]", shrink=0.8)
    fig.suptitle(f"Driven lines on {track.name} (first episode)", fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
