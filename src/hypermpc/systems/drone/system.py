"""The quadrotor with a rope-suspended payload (the paper's drone table and figure).

Paper settings (appendix C and Tables 12–14; the authors' code where they are silent, e.g.
the strides and state weights): horizon 100 samples at 100 Hz, strides 5 / 10, state weights
x, y 1, z 10, vx, vy 0.1, vz 1; HyperPM 8 control points, GRU 16, 8 features, σ_robust 0.05,
batch 128; HD_l GRU 16 + 2×128; res one layer of 32 (tanh) adding frame forces; ``hd_l_res``
and ``hyperpm_res`` predict the forces on top of the trained ``res``. A history of 100 samples
(the authors' code: 25), chosen on the validation split over three training seeds. Choices:
``docs/drone.md``."""

from __future__ import annotations

from dataclasses import replace

from hypermpc.experiment import (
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
from hypermpc.models import QUADROTOR
from hypermpc.predictors import (
    HyperDynamicsConfig,
    HyperPMConfig,
    ObserverConfig,
    PredictorSpec,
    ResidualConfig,
)
from hypermpc.systems.drone import report
from hypermpc.systems.drone.data import generate_drone_data
from hypermpc.systems.drone.report import BASE_OF
from hypermpc.systems.drone.study import ROPE_LENGTH_STUDY
from hypermpc.systems.drone.tracking import Tracking, TrackingConfig
from hypermpc.training import TrainConfig

__all__ = ["DRONE_SYSTEM", "PAPER", "QUICK", "TINY", "BASE_OF"]

_PAPER = {"const_l": 0.0655, "hd_l": 0.0252, "hyperpm": 0.0176, "res": 0.0186,
          "hd_l_res": 0.0184, "hyperpm_res": 0.0164}
"""The paper's drone prediction table (errors; improvements are against the same base)."""
_HYPERPM = HyperPMConfig(n_control_points=8, gru_size=16, features=8, hidden2=64,
                         delta_max=10.0, sigma_robust=0.05, band=3, last_point_on_const=True)
_RES = ResidualConfig(hidden=(32,), outputs=(7, 8, 9), inputs=tuple(range(3, 13)),
                      use_controls=False)
_HD = HyperDynamicsConfig(16, 128)
_DOB = ObserverConfig(samples=5)
"""The disturbance observer pools the last 5 history intervals (50 ms)."""
_N_REG = 0.0
"""HyperPM's L1 penalty on the deviations. The paper has no drone table; the authors'
default 0.05 weighs |Δθ| in newtons here (additive forces) and holds the horizontal forces
at θ_const. The sweep that chose 0 is in docs/drone.md."""
_TABLE = ("const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac", "hyperpm_dob", "res", "hd_l_res",
          "hyperpm_res")
_RATES = False
"""Whether the history networks also read the history's sample-to-sample increments. Off:
on the PID flights they lower the validation error of ``hd_l`` and HyperPM far beyond the
seeds' spread, but the MPC's own flights put increments into the history that the PID data
never showed, and every history network tracks far worse with them (docs/drone.md, "What
limits HyperPM"). Sweepable (``--set history_rates=false,true``)."""
_PREDICTORS = PaperPredictors(_HYPERPM, hd_l=_HD, res=_RES, n_reg=_N_REG,
                              history_rates=_RATES).specs(_TABLE, others=(
    PredictorSpec("dob", "long", 128, architecture=_DOB),
    PredictorSpec("hyperpm_dob", "long", 128, n_reg=_N_REG,
                  architecture=replace(_HYPERPM, observer=_DOB), history_rates=_RATES),
    PredictorSpec("hd_l_res", "long", 128, architecture=_HD, init_from="res", residual=_RES,
                  history_rates=_RATES),
    PredictorSpec("hyperpm_res", "long", 128, n_reg=_N_REG, architecture=_HYPERPM,
                  init_from="res", residual=_RES, history_rates=_RATES)))

_WINDOWS = dict(history=100, horizon=100, stride_train=5, stride_val=10, stride_test=5)
_EXTRAS = (PredictorSpec("hyperpm_free_end", "long", 128, n_reg=_N_REG,
                         architecture=replace(_HYPERPM, last_point_on_const=False),
                         history_rates=_RATES),)
"""HyperPM whose last control point is free (not forced to θ_const): trained by name, the
measurement that chose the default is in docs/drone.md."""
PAPER = Preset("paper", train=TrainConfig(epochs=2000), predictors=_PREDICTORS,
               n_episodes=300, extras=_EXTRAS, **_WINDOWS)
QUICK = Preset("quick", train=TrainConfig(epochs=12, steps_per_epoch=150, lr=5e-3,
                                          lr_schedule="cosine"),
               predictors=_PREDICTORS, n_episodes=300,
               steps={"const_l": (6, 100), "hd_l_res": (8, 150), "hyperpm_res": (8, 150)},
               extras=_EXTRAS, **_WINDOWS)
"""1800 steps per network model (1200 for the two on the residual model, whose steps cost
4–8 times more), a cosine decay from 5e-3 (docs/drone.md)."""
TINY = tiny_preset(QUICK, history=5, horizon=20, stride_train=20, stride_val=40,
                   stride_test=40, n_episodes=10)
"""For tests: a few episodes, a short horizon, a handful of steps."""


TRACKING = ClosedLoop(
    name="tracking", title="Trajectory tracking with HyperMPC (the paper's drone figure)",
    task=Tracking, needs_data=True,
    settings={"quick": TrackingConfig(n_episodes=3), "paper": TrackingConfig(n_episodes=30),
              "tiny": TrackingConfig(n_nodes=20, episode_s=0.4, n_episodes=1, cost_from_s=0.1,
                                     plant_timestep=1e-3)},
    controllers=("const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac", "hyperpm_dob", "oracle",
                 "res", "hd_l_res", "hyperpm_res", "oracle_res"),
    oracles=(Oracle("oracle", "const_l"), Oracle("oracle_res", "res")),
    options=(Option("--nodes", "MPC shooting intervals (× dt).", "n_nodes", int, 2),
             Option("--seconds", "Episode length, s.", "episode_s", float, 0.1),
             Option("--rope-length", "The plant's rope length, m.", "rope_length", float, 1e-3),
             Option("--method", "MPC solver.", "method", ("rti", "sqp", "ipopt"))),
    checks=(Check("hyperpm", "<=", 0.95, "const_l", metric="cost_mean", paper=0.91),
            Check("hyperpm", "<", 1.0, "oracle", metric="cost_mean"),
            Check("hyperpm", "<=", 0.05, metric="solver_failure_rate", paper=0.0)),
    figure=ClosedLoopFigure(channels=((0, "x − x_ref [m]"), (1, "y − y_ref [m]"),
                                      (2, "z − z_ref [m]")),
                            relative_to_reference=True, parameters_of="hyperpm",
                            parameter_rows=report.FORCES, needed=report.closed_loop_needed,
                            needed_label=report.NEEDED_LABEL))

DRONE_SYSTEM = System(
    name="drone", title="Quadrotor with a rope-suspended payload — prediction and tracking",
    model=QUADROTOR, state_weights=(1, 1, 10, 0, 0, 0, 0, 0.1, 0.1, 1, 0, 0, 0),
    presets={"quick": QUICK, "paper": PAPER, "tiny": TINY},
    data=DataSource(generate=generate_drone_data, options=(
        Option("--rope-length", "Rope length L, m (the paper: 1).", "rope_length", float, 1e-3),
        Option("--rope", "Rope model: the paper's massless tendon or a chain of links.",
               "rope", ("tendon", "chain")),
        Option("--episode-seconds", "Episode length, s.", "episode_s", float, 1.0))),
    reference="const_l", table=_TABLE, proposed="hyperpm",
    paper={n: {"error": e} for n, e in _PAPER.items()},
    paper_title="\"Long-horizon prediction error for drone with payload\"",
    description="MuJoCo quadrotor (1.325 kg) with a 0.5 kg payload on a 1 m rope attached at "
    "its centre of mass; 20 s flights of a cascaded PID along random altitude and attitude "
    "references.",
    checks=(Check("hyperpm", "<", 1.0, "hd_l", paper=0.698),
            Check("hd_l", "<", 1.0, "const_l", paper=0.385),
            Check("hyperpm_res", "<", 1.0, "res", paper=0.882),
            Check("hyperpm", ">=", 0.5, metric="r2_horizontal", section="anticipation")),
    tasks=(TRACKING,),
    sections=report.sections(_PAPER), prediction_figures=report.FIGURES,
    figures=report.tracking_figures, docs="docs/drone.md", studies=(ROPE_LENGTH_STUDY,))
