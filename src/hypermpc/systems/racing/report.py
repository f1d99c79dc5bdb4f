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

from hypermpc.experiment import Anticipation, Section, anticipation_section
from hypermpc.experiment.tables import Table, code, fmt
from hypermpc.models.car import GRAVITY, MASS, SINGLE_TRACK, WHEELBASE

__all__ = ["true_l_r", "sections", "race_needed", "race_figures"]


def true_l_r(windows, sample_time: float) -> np.ndarray:
    """``[W, H, P]`` the ``l_r`` that gives the model the plant's front load over each
    window's horizon (NaN for every other parameter)."""
    theta = np.full(windows.states.shape[:2] + (SINGLE_TRACK.n_params,), np.nan)
    front = windows.extras["fz_fl"] + windows.extras["fz_fr"]
    theta[..., SINGLE_TRACK.parameter_index("l_r")] = front * WHEELBASE / (MASS * GRAVITY)
    return theta


TRUE_L_R = "truth"
"""The row of the plant's own front load, as an l_r."""


def implied_height(l_r: np.ndarray, ax: np.ndarray) -> dict:
    """The centre-of-gravity height an ``l_r`` trajectory implies: the least-squares slope
    of ``l_r`` on the longitudinal acceleration, ``l_r = l_r0 − (h / g)·a_x`` (a load of
    ``m a_x h / L`` moves rearwards), so ``h = −g·slope``; with the fit's R²."""
    l_r, ax = np.asarray(l_r, float).ravel(), np.asarray(ax, float).ravel()
    keep = np.isfinite(l_r) & np.isfinite(ax)
    l_r, ax = l_r[keep], ax[keep]
    centred = ax - ax.mean()
    slope = float(np.dot(centred, l_r - l_r.mean()) / np.dot(centred, centred))
    residual = l_r - l_r.mean() - slope * centred
    total = float(np.sum((l_r - l_r.mean()) ** 2))
    return {"height": -GRAVITY * slope,
            "r2": 1 - float(np.sum(residual ** 2)) / total if total > 0 else float("nan")}


def _load_transfer(ctx) -> dict | None:
    """Per predictor, the CG height its l_r over the test horizons implies, beside the
    plant's truth (its front loads as l_r) and its configured height."""
    from hypermpc.experiment.anticipation import _theta_at_samples
    from hypermpc.systems.racing.plant import CarConfig

    index = SINGLE_TRACK.parameter_index("l_r")
    rows, truth = {}, None
    for name, result in ctx.evaluations.items():
        windows = result["windows"]
        if "ax" not in windows.extras:
            return None
        theta = _theta_at_samples(np.asarray(result["theta_half"]), windows.states.shape[1])
        if theta.shape[-1] != SINGLE_TRACK.n_params:
            continue
        rows[name] = implied_height(theta[..., index], windows.extras["ax"])
        if truth is None:
            truth = implied_height(true_l_r(windows, 0.0)[..., index], windows.extras["ax"])
    if not rows:
        return None
    return {**rows, TRUE_L_R: truth, "plant_height": {"height": CarConfig().h_cog}}


def _render_load_transfer(rows: dict, results: dict) -> list[str]:
    table = [(code(n) if n != TRUE_L_R else "the plant's front load",
              fmt(r.get("height"), ".3f"), fmt(r.get("r2"), ".3f"))
             for n, r in rows.items() if n != "plant_height"]
    height = rows.get("plant_height", {}).get("height")
    return Table(("predictor", "implied CG height [m]", "R² of l_r on a_x"), table).markdown() + [
        "", f"The plant's centre of gravity is {fmt(height, '.3f')} m high. The implied "
        "height is −g times the slope of l_r on the longitudinal acceleration over every test "
        "horizon (a load m a_x h / L moves rearwards under acceleration a_x); a constant l_r "
        "implies none. The plant's row fits its own front loads the same way."]


def _driving(ctx) -> dict | None:
    """How the driver of the data drives, by the race's own measures (every episode of the
    data, sampled at the race's control period)."""
    from hypermpc.systems.racing.race import RaceConfig, driving_statistics

    config = RaceConfig()
    step = max(1, round(config.dt / ctx.dataset.schema.sample_time))
    rows = [np.column_stack([e.states, e.controls])[::step] for e in ctx.dataset.episodes]
    if not rows:
        return None
    stats = [driving_statistics(r, config.dt, config.delta_max) for r in rows if len(r) > 1]
    return {"data": {k: float(np.mean([s[k] for s in stats])) for k in stats[0]}}


def _render_driving(rows: dict, results: dict) -> list[str]:
    names = ("v_x_p95", "v_y_p95", "omega_rate_p95", "steer_at_limit")
    race = results.get("mpc", {})
    table = [("the driver's data", *(fmt(rows["data"].get(k), ".3g") for k in names))]
    table += [(code(n), *(fmt(m.get(f"{k}_mean"), ".3g") for k in names))
              for n, m in race.items()]
    return Table(("who drives", "v_x p95 [m/s]", "|v_y| p95 [m/s]", "|dω/dt| p95 [m/s²]",
                  "steering at its limit [fraction]"), table).markdown() + [
        "", "Means over the data's episodes and over each controller's race episodes; "
        "dω/dt over one control period, the limit within 5 % of the race's steering bound."]


def sections():
    """The racing system's own report sections."""
    return (Section("driving", "How the MPC drives against the driver of the data",
                    _driving, _render_driving),
            Section("load_transfer", "Load transfer: the CG height each predictor's l_r "
                    "implies", _load_transfer, _render_load_transfer),
            anticipation_section(Anticipation(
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
