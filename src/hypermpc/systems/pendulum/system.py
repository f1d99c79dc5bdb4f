"""The pendulum with gear backlash (the paper's Table 1): the system declaration.

Paper settings (appendix B and Tables 8–11; the authors' code where they are silent, e.g. the
history): history 50, horizon 250 samples at 100 Hz, 2000 epochs, AdamW 5e-4. Choices:
``docs/pendulum.md``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hypermpc.experiment import (
    TINY_TRAIN,
    Check,
    ClosedLoop,
    ClosedLoopFigure,
    DataSource,
    Option,
    Oracle,
    PaperPredictors,
    Preset,
    System,
    tiny_preset,
)
from hypermpc.models import PENDULUM
from hypermpc.predictors import HyperDynamicsConfig, HyperPMConfig, ResidualConfig
from hypermpc.systems.pendulum import report
from hypermpc.systems.pendulum.data import generate_pendulum_data
from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig
from hypermpc.training import TrainConfig

__all__ = ["PENDULUM_SYSTEM", "PAPER", "QUICK", "TINY"]

_PAPER_PREDICTION = {
    "const_s": (0.670, 0.00), "const_l": (0.588, 12.23), "hd_s": (28.766, -4195.94),
    "hd_l": (0.626, 6.51), "res": (0.618, 7.77), "hyperpm": (0.447, 33.19),
    "hyperpm_eac": (0.475, 29.11)}
"""Table 1's prediction columns (and the EAC ablation table): error, improvement [%]."""
_PAPER_MPC = {
    "const_s": ("105.57 ± 10.96", 0.0, 0.05), "const_l": ("106.17 ± 1.92", 0.0, 0.15),
    "hd_s": ("115.54 ± 10.08", 0.0, 0.45), "hd_l": ("85.92 ± 0.54", 0.0, 0.95),
    "hyperpm": ("34.98 ± 7.21", 1.0, 0.0), "oracle": ("94.10 ± 1.24", 0.0, 0.0)}
"""Table 1's MPC columns: cost, success rate, fraction of episodes with a solver failure."""

_HYPERPM = HyperPMConfig(n_control_points=25, gru_size=4, features=8, hidden2=64,
                         delta_max=1.0, sigma_robust=0.2, band=3, last_point_on_const=True)
_PAPER_NETWORKS = PaperPredictors(_HYPERPM, hd_s=HyperDynamicsConfig(4, 512),
                                  hd_l=HyperDynamicsConfig(32, 128),
                                  res=ResidualConfig((16,), (1,)))
"""The paper's appendix tables; hl2 and band from the reference code."""

_WINDOWS = dict(history=50, horizon=250, stride_train=5, stride_val=50, stride_test=25)
PAPER = Preset("paper", train=TrainConfig(epochs=2000), predictors=_PAPER_NETWORKS.specs(),
               n_episodes=360, **_WINDOWS)
QUICK = Preset("quick", train=TrainConfig(epochs=40, steps_per_epoch=200, lr=5e-3,
                                          lr_schedule="cosine"),
               predictors=replace(_PAPER_NETWORKS, hyperpm=replace(_HYPERPM, gru_size=16)
                                  ).specs(), n_episodes=360,
               steps={"const_l": (12, 100), "const_s": (15, 200), "hd_s": (15, 200),
                      "res": (10, 200)},
               **_WINDOWS)
"""8000 steps per long-horizon network model (``res``: 2000), a cosine decay from 5e-3,
HyperPM's GRU 16."""
TINY = tiny_preset(QUICK, train=replace(TINY_TRAIN, steps_per_epoch=5),
                   predictors=_PAPER_NETWORKS.specs(), history=20, horizon=40, stride_train=20,
                   stride_val=40, stride_test=40, n_episodes=12)
"""For tests: a few episodes, a short horizon, a handful of steps (the paper's GRU 4)."""


SWINGUP = ClosedLoop(
    name="swingup", title="Swing-up MPC (Table 1, MPC columns)", task=SwingUp,
    settings={"quick": SwingUpConfig(), "paper": SwingUpConfig(),
              "tiny": SwingUpConfig(n_nodes=30, episode_s=0.3, n_episodes=2)},
    controllers=("const_s", "const_l", "hd_s", "hd_l", "hyperpm", "hyperpm_eac", "oracle"),
    oracles=(Oracle("oracle", "const_l", {"backlash": False},
                    {"quick": 100, "paper": 360, "tiny": 12}),),
    options=(Option("--nodes", "MPC shooting intervals (× dt).", "n_nodes", int, 2),
             Option("--coarse-nodes", "Put the --nodes × dt horizon on this many intervals: "
                    "--fine-nodes of dt, then growing.", "coarse_nodes", int, 2),
             Option("--fine-nodes", "Intervals of dt at the start of a --coarse-nodes grid.",
                    "fine_nodes", int, 1),
             Option("--seconds", "Episode length, s.", "episode_s", float, 0.01),
             Option("--no-backlash", "Control the pendulum without backlash.", type=bool,
                    apply=lambda settings, _: replace(settings, backlash_deg=None)),
             Option("--method", "MPC solver.", "method", ("rti", "sqp", "ipopt")),
             Option("--rti-iterations", "Gauss–Newton SQP iterations per step of --method "
                    "rti (the paper's real-time iteration: 1).", "rti_iterations", int, 1),
             Option("--terminal-scale", "Terminal weight = this × Q (the paper: 10; the "
                    "reference code: 350).", "terminal_scale", float, 0.0),
             Option("--hard-torque-bound", "Hard |τ| ≤ 1 at every node (the paper's "
                    "formulation) instead of the soft bound from node 2 on.", type=bool,
                    apply=lambda settings, _: replace(settings, soft_torque=None)),
             Option("--qp-accept-tol", "Take an unconverged QP step whose relative KKT "
                    "residual is at most this (0: count it as a failure).", "qp_accept_tol",
                    float, 0.0),
             Option("--qp-budget", "At most this many QP iterations per step, no retry (a "
                    "step that needs more takes the QP's iterate and counts as failed).",
                    "qp_budget", int, 1),
             Option("--qp-cond-n", "Partially condense the QP to this many stages (0: no "
                    "condensing; default ⌈nodes/8⌉).", type=int, minimum=0,
                    apply=lambda settings, n: replace(settings, qp_cond_n=n or None))),
    paper={n: {"cost": c, "success": s, "failures": f} for n, (c, s, f) in _PAPER_MPC.items()},
    checks=(Check("hyperpm", ">=", 0.9, metric="success_rate", paper=1.0),
            Check("hyperpm", "<=", 0.05, metric="solver_failure_rate", paper=0.0),
            *(Check(n, "<=", 0.2, metric="success_rate", paper=0.0)
              for n in ("const_s", "const_l", "hd_l", "oracle"))),
    figure=ClosedLoopFigure(channels=((0, "q [rad]"), (2, "τ [N m]")),
                            target=(np.pi, None), target_period=(2 * np.pi, None),
                            shade="contact", shade_label="gears apart", parameters_of="hyperpm"))

PENDULUM_SYSTEM = System(
    name="pendulum", title="Pendulum with backlash — long-horizon prediction and swing-up",
    model=PENDULUM, state_weights=(1.0, 1.0),
    presets={"quick": QUICK, "paper": PAPER, "tiny": TINY},
    data=DataSource(generate=generate_pendulum_data, options=(
        Option("--no-backlash", "Simulate the pendulum without backlash (sanity-check data).",
               type=bool, apply=lambda kw, v: {**kw, "backlash": False}),
        Option("--bang-bang-episodes", "This many more episodes with MPC-like bang-bang "
               "torques (not in the paper; the first --episodes are unchanged).",
               "bang_bang_episodes", int, 0))),
    paper={n: {"error": e, "improvement": i} for n, (e, i) in _PAPER_PREDICTION.items()},
    paper_title="Table 1, prediction columns; the EAC ablation table for `hyperpm_eac`",
    description="MuJoCo pendulum with ±15° of gear backlash (30° of play, as in the paper), "
    "10 s episodes under random B-spline torques.",
    checks=(Check("hyperpm", "<=", 0.8, "const_l", paper=0.760),
            Check("hyperpm", "<", 1.0, "hd_l", paper=0.714)),
    tasks=(SWINGUP,),
    sections=(report.GEAR_RATIO,), prediction_figures=report.FIGURES,
    proposed="hyperpm", docs="docs/pendulum.md", window_classes=report.WINDOW_CLASSES)
