"""Racing: the simulated lab car (slipx double track) — prediction on its driving data.

The plant (:mod:`hypermpc.systems.racing.plant`) has load transfer, load-sensitive and
relaxing tyres, a servo, a drivetrain and a delay that the single-track model does not; its
data (:mod:`hypermpc.systems.racing.data`) are a randomised driver's laps of three lab
tracks in the real logs' columns. The predictors are the paper's car networks (appendix
D.3, :data:`hypermpc.systems.f1tenth.system.CAR_NETWORKS`) on the same single-track model
and windows as the real logs, except HyperPM's penalty n_reg (0, chosen on the validation
split over training seeds). The race (:mod:`hypermpc.systems.racing.race`): a Frenet-frame
HyperMPC with N = 80 over 2.64 s at 33 Hz drives the plant for 30 s from spread starts on a
track of the data and one that is not (``docs/racing.md``).
"""

from __future__ import annotations

from dataclasses import replace

from hypermpc.experiment import (
    Check,
    ClosedLoop,
    ClosedLoopFigure,
    DataSource,
    Option,
    Oracle,
    Preset,
    System,
    tiny_preset,
)
from hypermpc.models.car import SINGLE_TRACK
from hypermpc.systems.f1tenth.data import F1TENTH_HISTORY, F1TENTH_HORIZON, F1TENTH_STRIDE
from hypermpc.systems.f1tenth.system import CAR_NETWORKS
from hypermpc.systems.racing import report
from hypermpc.systems.racing.data import generate_racing_data
from hypermpc.systems.racing.race import Race, RaceConfig, race_description
from hypermpc.training import TrainConfig

__all__ = ["RACING_SYSTEM", "PAPER", "QUICK", "TINY"]

_PAPER_CAR = {"const_s": 0.0240, "const_l": 0.0177, "hd_s": 0.0501, "hd_l": 0.0137,
              "res": 0.0091, "hyperpm": 0.0123, "hyperpm_eac": 0.0147}
"""The paper's car prediction table (on the real car's logs, not this plant's)."""
_N_REG = 0.0
"""HyperPM's L1 penalty on its deviations. The paper's car value 0.2 held l_r and the tyre
parameters near θ_const on this plant; the sweep over training seeds that chose 0 (on the
validation split) is in docs/racing.md."""
_PREDICTORS = replace(CAR_NETWORKS, n_reg=_N_REG).specs(
    ("const_l", "const_s", "hyperpm", "hd_l", "hyperpm_eac", "res", "hd_s"))
_WINDOWS = dict(history=F1TENTH_HISTORY, horizon=F1TENTH_HORIZON, stride_train=F1TENTH_STRIDE,
                stride_val=F1TENTH_STRIDE, stride_test=F1TENTH_STRIDE)
PAPER = Preset("paper", train=TrainConfig(epochs=2000), predictors=_PREDICTORS,
               n_episodes=120, **_WINDOWS)
QUICK = Preset("quick", train=TrainConfig(epochs=12, steps_per_epoch=150, lr=5e-3,
                                          lr_schedule="cosine"),
               predictors=_PREDICTORS, n_episodes=60,
               steps={"const_l": (6, 100), "const_s": (6, 100), "hd_s": (6, 100)}, **_WINDOWS)
"""1800 steps per network model (600 for the cheap ones), cosine decay from 5e-3."""
TINY = tiny_preset(QUICK, history=10, horizon=20, stride_train=20, stride_val=40,
                   stride_test=40, n_episodes=6)
"""For tests: a few short episodes, a short horizon, a handful of steps."""

_L_R = (SINGLE_TRACK.parameter_index("l_r"),)
_PAPER_RACE = {"const_s": {"solve_ms": 10.76}, "const_l": {"solve_ms": 10.53},
               "hd_s": {"solve_ms": 13.42, "inference_ms": 1.56},
               "hd_l": {"solve_ms": 10.65, "inference_ms": 1.48},
               "res": {"solve_ms": 23.73},
               "hyperpm": {"solve_ms": 10.61, "inference_ms": 1.85}}
"""The paper's solve and inference times on the real car's laptop CPU, ms (means; its table
"Comparison of MPC solve time, and parameter inference time")."""
RACE = ClosedLoop(
    name="race", title="The race: 30 s runs from spread starts on two tracks",
    task=Race,
    settings={"quick": RaceConfig(n_episodes=10), "paper": RaceConfig(n_episodes=10),
              "tiny": RaceConfig(n_nodes=20, horizon_s=0.66, episode_s=0.6, n_episodes=2)},
    controllers=("const_s", "const_l", "hd_s", "hd_l", "res", "hyperpm", "hyperpm_eac",
                 "oracle"),
    oracles=(Oracle("oracle", "const_l"),), describe=race_description, paper=_PAPER_RACE,
    options=(Option("--nodes", "MPC shooting intervals.", "n_nodes", int, 2),
             Option("--seconds", "Episode length, s.", "episode_s", float, 0.1),
             Option("--track", "A TUM-format track file (or a lab track's name) to race on "
                    "instead of the two race tracks.", type=str,
                    apply=lambda settings, path: replace(settings, tracks=(path,))),
             Option("--step-length", "Fraction of each Gauss-Newton step taken (1: full "
                    "steps).", "step_length", float, 1e-3),
             Option("--method", "MPC solver.", "method", ("rti", "sqp", "ipopt"))),
    checks=(Check("hyperpm", "<=", 0.95, "const_l", metric="cost_mean"),
            Check("hyperpm", "<", 1.0, "hd_l", metric="cost_mean"),
            Check("hyperpm", "<", 1.0, "res", metric="cost_mean"),
            Check("hyperpm", "<=", 1.0, "const_l", metric="safety_mean"),
            Check("hyperpm", "<=", 1.0, "const_l", metric="track_exits_mean"),
            Check("hyperpm", "<=", 0.05, metric="solver_failure_rate", paper=0.0)),
    figure=ClosedLoopFigure(channels=((1, "n [m]"), (3, "v_x [m/s]"), (7, "δ [rad]")),
                            parameters_of="hyperpm", parameter_rows=_L_R,
                            needed=report.race_needed,
                            needed_label="l_r of the plant's front load"))

RACING_SYSTEM = System(
    name="racing", title="Racing — the simulated lab car: prediction and the race",
    model=SINGLE_TRACK, state_weights=(1.0, 1.0, 1.0),
    presets={"quick": QUICK, "paper": PAPER, "tiny": TINY},
    data=DataSource(generate=generate_racing_data, options=(
        Option("--episode-seconds", "Episode length, s.", "episode_s", float, 1.0),
        Option("--track", "A TUM-format track file (x_m, y_m, w_tr_right_m, w_tr_left_m) to "
               "drive on instead of the three lab tracks.", type=str,
               apply=lambda options, path: {**options, "tracks": (path,)}))),
    paper={n: {"error": e} for n, e in _PAPER_CAR.items()},
    paper_title="\"Long-horizon prediction error for F1TENTH car\" (the real car's logs)",
    description="slipx's double-track car set up as the lab car, driven by a randomised "
    "pure-pursuit driver around three lab tracks at 100 Hz.",
    checks=(Check("hyperpm", "<=", 0.85, "const_l", paper=0.695),
            Check("hyperpm", "<", 1.0, "hd_l", paper=0.898)),
    tasks=(RACE,), figures=report.race_figures,
    sections=report.sections(), proposed="hyperpm", docs="docs/racing.md")
