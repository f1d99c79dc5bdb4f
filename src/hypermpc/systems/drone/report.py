"""The drone's report beyond the engine's: prediction by base model, the anticipation of the
force the nominal model needs, tracking cost relative to ``const_l``, the prediction figures
and the 3-D figure of a tracking episode.

The force the nominal model needs is the truth of the anticipation section and the reference
drawn over the predicted forces, in the prediction and the closed-loop figures.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d

from hypermpc.evaluation.mpc_figures import plot_paths_3d
from hypermpc.experiment import (
    Anticipation,
    BaseComparison,
    ParameterFigure,
    PredictionFigures,
    RelativeCost,
    Section,
    anticipation_section,
    comparison_section,
    pick_windows,
    relative_cost_section,
)
from hypermpc.models import QUADROTOR
from hypermpc.models.quadrotor import GRAVITY, PAYLOAD_MASS

__all__ = ["BASE_OF", "FORCES", "NEEDED_LABEL", "needed_force", "window_theta", "model_needed",
           "closed_loop_needed", "sections", "FIGURES", "tracking_figures"]

BASE_OF = {"const_l": "const_l", "hd_l": "const_l", "dob": "const_l", "hyperpm": "const_l",
           "hyperpm_eac": "const_l", "hyperpm_dob": "const_l", "res": "res", "hd_l_res": "res",
           "hyperpm_res": "res"}
"""Each predictor's ``const_l`` of the same dynamics model (nominal or residual)."""

FORCES = tuple(QUADROTOR.parameter_names.index(f) for f in ("fx", "fy", "fz"))
"""The θ rows of the additive frame forces."""
NEEDED_LABEL = "needed: rope + m_p(v̇ + g)"


def needed_force(velocity: np.ndarray, rope: np.ndarray, dt: float) -> np.ndarray:
    """``[..., T, 3]`` the force the nominal model (vehicle + payload as one mass) needs:
    the rope's pull on the vehicle plus ``m_p (v̇ + g e_z)`` (docs/drone.md), averaged over
    90 ms (a rope snapping taut is an impulse: one sample of hundreds of newtons)."""
    accel = np.gradient(velocity, dt, axis=-2)
    force = rope + PAYLOAD_MASS * (accel + np.array([0.0, 0.0, GRAVITY]))
    return uniform_filter1d(force, size=9, axis=-2, mode="nearest")


def _as_theta(force: np.ndarray) -> np.ndarray:
    """``[..., 3]`` forces as ``[..., P]`` θ rows (NaN where no force)."""
    out = np.full(force.shape[:-1] + (QUADROTOR.n_params,), np.nan)
    out[..., list(FORCES)] = force
    return out


def window_theta(windows, dt: float) -> np.ndarray:
    """``[W, H, P]`` the needed force over every window's horizon as θ rows."""
    rope = np.stack([windows.extras[f"rope_f{c}"] for c in "xyz"], axis=-1)
    return _as_theta(needed_force(windows.states[..., 7:10], rope, dt))


@functools.cache
def _window_rates():
    """The nominal model's state derivative over ``[W, H]`` states and controls under one
    θ, jitted once per process (every scored predictor reuses it)."""
    import jax

    return jax.jit(jax.vmap(jax.vmap(QUADROTOR.f_jax, in_axes=(0, 0, None)),
                            in_axes=(0, 0, None)))


def model_needed(windows, dt: float, theta_const: np.ndarray) -> np.ndarray:
    """``[W, H, P]`` the force the nominal model, with ``theta_const``'s drag, thrust and
    mass, needs on each window's measured trajectory: ``m (v̇ − a)``, ``a`` the model's
    acceleration without additive forces at the measured states and thrusts, averaged over
    90 ms like :func:`needed_force`. It differs from the rope's account where the fitted
    drag or thrust coefficient does not match the vehicle's."""
    theta = np.array(theta_const, dtype=float)
    theta[list(FORCES)] = 0.0
    velocity = windows.states[..., 7:10]
    model = np.asarray(_window_rates()(windows.states, windows.controls,
                                       theta.astype(np.float32)))[..., 7:10]
    mass = theta[QUADROTOR.parameter_index("m")]
    force = mass * (np.gradient(velocity, dt, axis=-2) - model)
    return _as_theta(uniform_filter1d(force, size=9, axis=-2, mode="nearest"))


def closed_loop_needed(episode, period: float) -> np.ndarray:
    """``[T, P]`` the needed force at every step of a closed-loop episode."""
    rope = np.stack([episode.hidden[f"rope_f{c}"] for c in "xyz"], axis=-1)
    return _as_theta(needed_force(episode.states[:, 7:10], rope, period)[:-1])


def tracking_figures(ctx) -> list[Path]:
    """The first tracking episode in 3-D: reference, vehicle and payload per controller."""
    tracked = ctx.closed_loop.get("tracking")
    if not tracked:
        return []
    decl = ctx.system.task("tracking")
    task = decl.task(decl.settings_for(ctx.preset.name), ctx.dataset.subset(ctx.split["test"]))
    shown = [n for n in ("const_l", "hyperpm", "oracle") if n in tracked] or list(tracked)[:3]
    first = tracked[shown[0]]["episodes"][0]
    task.begin_episode(first.x0)
    reference = np.stack([task.reference(k)[0, :3] for k in range(first.states.shape[0])])
    paths = {}
    for name in shown:
        e = tracked[name]["episodes"][0]
        payload = np.stack([e.hidden[f"payload_{c}"] for c in "xyz"], axis=-1)
        paths[name] = (e.states[:, :3], payload)
    return [plot_paths_3d(ctx.fig_dir / "mpc_tracking_3d.png", reference, paths,
                          title=f"Tracking, {task.describe_initial(first.x0)}: vehicle (solid) "
                          "and payload (dotted)")]


def sections(paper: Mapping[str, float]) -> tuple[Section, ...]:
    """The drone's sections; ``paper``: the paper's test errors (its drone table)."""
    return (
        comparison_section(BaseComparison(
            "prediction_by_base", "Prediction by base model (paper: drone table)", BASE_OF,
            ("base model", "predictor", "error", "improvement vs the base's `const_l` [%]",
             "paper error", "paper improvement [%]"), paper,
            base_labels={"const_l": "nominal", "res": "residual"},
            note=lambda rows: ["", "The residual model's `const_l` is `res` (the network with "
                               "constant forces); `hyperpm_eac` is HyperPM without the planned "
                               "thrusts."])),
        anticipation_section(Anticipation(
            truth=window_theta, groups=(("horizontal", ("fx", "fy")), ("vertical", ("fz",))),
            predictors=("const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac", "hyperpm_dob"),
            model_truth=model_needed,
            note="The truth is the force the nominal model needs: the rope's pull plus m_p(v̇ + "
            "g), averaged over 90 ms. The residual variants' forces add to their network's own "
            "and are not scored.")),
        relative_cost_section(RelativeCost(
            "tracking_relative", "Tracking cost relative to `const_l` (paper: drone figure)",
            "const_l", metrics=(("position_rmse_median", "position RMSE (median) [m]"),),
            note=("The paper's figure: `hyperpm` ≈ 0.91 of `const_l`'s cost, below the "
                  "oracle's and `hd_l`'s, for both base models.",))))


def _most_swing(ctx, w) -> list[int]:
    """The windows where the payload swings most, one per episode (no model's error looked
    at): by the payload's horizontal offset from the vehicle, not by the force, whose largest
    spread comes from the impulse of a rope snapping taut."""
    offset = np.stack([w.extras[f"payload_{c}"] for c in "xy"], axis=-1) - w.states[..., :2]
    return pick_windows(-offset.std(axis=1).sum(axis=1), w.episode, 3)


FIGURES = PredictionFigures(
    _most_swing, margin=0.1, states=(0, 1, 2, 7, 8, 9), relative=(0, 1, 2), parameters=(
        ParameterFigure(("hyperpm", "hd_l"), "{name}_forces.png",
                        needed=lambda ctx, w: window_theta(w, ctx.dataset.schema.sample_time),
                        label="{name}", title="{name}'s forces over the horizon vs the force "
                        "the nominal model needs", options=dict(
                            show=FORCES, needed_label=NEEDED_LABEL, needed_quantile=0.02)),))
"""Rollouts of positions and velocities; HyperPM's and HD_l's forces against the needed."""
