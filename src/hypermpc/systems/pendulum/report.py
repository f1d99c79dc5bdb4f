"""The pendulum's report beyond the engine's: HyperPM's gear ratio with the gears in and out
of contact (the paper's interpretation of θ), and the prediction figures on windows chosen
by the gear contact."""

from __future__ import annotations

import numpy as np

from hypermpc.experiment import (
    ParameterFigure,
    PredictionFigures,
    Section,
    WindowClass,
    pick_windows,
)
from hypermpc.models import PENDULUM

__all__ = ["GEAR_RATIO", "FIGURES", "WINDOW_CLASSES"]


def _torque_reverses(w) -> np.ndarray:
    """The planned torque changes sign within the horizon, counting only torques above a
    tenth of the largest in these windows (the gears cross their play when it does)."""
    u = w.controls[..., 0]
    strong = np.abs(u) > 0.1 * np.abs(u).max()
    return ((u > 0) & strong).any(axis=1) & ((u < 0) & strong).any(axis=1)


def _engaged(w) -> np.ndarray:
    """The gears touch over the whole horizon (the simulator's contact signal)."""
    contact = w.extras.get("contact")
    return np.zeros(len(w.start), bool) if contact is None else contact.min(axis=1) > 0.5


WINDOW_CLASSES = (
    WindowClass("planned torque reverses", _torque_reverses),
    WindowClass("no torque reversal", lambda w: ~_torque_reverses(w)),
    WindowClass("gears engaged throughout", _engaged))
"""Where the planned controls should matter (a torque reversal parts the gears) and where
they should not."""


def _gear_ratio(ctx) -> dict | None:
    """HyperPM's gr / θ_const averaged while the gears touch and while they do not."""
    r = ctx.evaluations.get("hyperpm")
    if r is None or "contact" not in r["windows"].extras:
        return None
    i = PENDULUM.parameter_index("gr")
    ratio = r["theta_half"][:, ::2, i] / float(np.asarray(r["predictor"].theta_const)[i])
    on = r["windows"].extras["contact"] > 0.5
    return {"in_contact": float(ratio[on].mean()), "out_of_contact": float(ratio[~on].mean()),
            "fraction_out_of_contact": float((~on).mean())}


def _render_gear_ratio(gr: dict, results: dict) -> list[str]:
    drops = gr["out_of_contact"] <= gr["in_contact"] - 0.1
    return [f"HyperPM's gr / θ_const over the test windows: {gr['in_contact']:.3f} while the "
            f"gears touch, {gr['out_of_contact']:.3f} while they do not "
            f"({100 * gr['fraction_out_of_contact']:.0f} % of the samples). The paper's gr "
            "drops towards 0 in free play: " + ("reproduced." if drops else "**not "
                                                "reproduced** (docs/pendulum.md).")]


GEAR_RATIO = Section("hyperpm_gear_ratio_by_contact", "HyperPM's gear ratio and the gear "
                     "contact", _gear_ratio, _render_gear_ratio)


def _contact(ctx, w) -> np.ndarray:
    """``[W, H]`` 1 where the gears touch over every window's horizon."""
    return w.extras.get("contact", np.ones(w.states.shape[:2]))


def _half_in_contact(ctx, w) -> list[int]:
    """Windows with the gears in contact about half of the time in 2–8 long phases (chosen
    without looking at any model's error)."""
    contact = _contact(ctx, w)
    changes = np.abs(np.diff(contact, axis=1)).sum(axis=1)
    score = np.abs(contact.mean(axis=1) - 0.5) + 0.5 * ((changes < 2) | (changes > 8))
    return pick_windows(score + 0.01 * changes, w.episode, 4)


FIGURES = PredictionFigures(_half_in_contact, margin=0.5, parameters=(
    ParameterFigure(("hyperpm",), "hyperpm_parameters.png", _contact, "gears in contact"),))
"""Every table model's rollout and HyperPM's θ above the gear contact."""
