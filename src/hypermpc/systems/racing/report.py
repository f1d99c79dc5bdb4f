"""The racing report beyond the engine's: the front axle's load, predicted against the plant's.

The single-track model loads its front axle with ``F_zf = m g l_r / L``: a predictor that
moves ``l_r`` over the horizon moves the front load (the paper's interpretability section
reads HyperPM's ``l_r`` as load transfer). The plant knows the true front load at every
sample (:data:`~hypermpc.systems.racing.data.HIDDEN_EXTRAS`), so the ``l_r`` that would put
the model's front load on it, ``F_zf,true · L / (m g)``, is the ground truth of the
anticipation section.
"""

from __future__ import annotations

import numpy as np

from hypermpc.experiment import Anticipation, anticipation_section
from hypermpc.models.car import GRAVITY, MASS, SINGLE_TRACK, WHEELBASE

__all__ = ["true_l_r", "sections", "race_needed", "race_figures"]


def true_l_r(windows, sample_time: float) -> np.ndarray:
    """``[W, H, P]`` the ``l_r`` that gives the model the plant's front load over each
    window's horizon (NaN for every other parameter)."""
    theta = np.full(windows.states.shape[:2] + (SINGLE_TRACK.n_params,), np.nan)
    front = windows.extras["fz_fl"] + windows.extras["fz_fr"]
    theta[..., SINGLE_TRACK.parameter_index("l_r")] = front * WHEELBASE / (MASS * GRAVITY)
    return theta


def sections():
    """The racing system's own report sections."""
    return (anticipation_section(Anticipation(
        true_l_r, (("front_load", ("l_r",)),),
        note="Truth: the l_r that puts the single-track model's front load m g l_r / L on "
             "the plant's (the sum of its front wheels' loads); predictors whose l_r is "
             "constant score R² ≤ 0 by construction.")),)


def race_needed(episode, period: float) -> np.ndarray:
    """``[T, P]`` at every race step the ``l_r`` that puts the model's front load on the
    plant's (NaN for every other parameter)."""
    theta = np.full((len(episode.applied), SINGLE_TRACK.n_params), np.nan)
    front = episode.hidden["fz_front"][:-1]
    theta[:, SINGLE_TRACK.parameter_index("l_r")] = front * WHEELBASE / (MASS * GRAVITY)
    return theta


def race_figures(ctx) -> list:
    """The first race episode's driven line per controller (``const_l``, ``hyperpm``)."""
    from hypermpc.systems.racing.figures import race_lines_figure

    raced = ctx.closed_loop.get("race")
    if not raced:
        return []
    decl = ctx.system.task("race")
    task = decl.task(decl.settings_for(ctx.preset.name))
    shown = [n for n in ("const_l", "hyperpm") if n in raced] or list(raced)[:2]
    first = raced[shown[0]]["episodes"][0]
    track = task.tracks[int(first.x0[0])]
    lines = {name: raced[name]["episodes"][0].states for name in shown}
    return [race_lines_figure(ctx.fig_dir / "race_lines.png", track, lines)]
