"""The F1TENTH long-horizon prediction experiment on the real logs: presets and registration.

Paper settings (appendix tables; reference §5.7 for the rest): history 50 samples, horizon
85 samples at 100 Hz, stride 5, state weights [v_x: 1, v_y: 1, r: 1]; HyperPM with 8 control
points, GRU 16, 32 features per control point, σ_robust 0.5, n_reg 0.2, Δ_max 0.5, batch 128;
HD_l and HD_s GRU 16 + 2×128, batch 256; res one hidden layer of 64 (tanh). From the
reference code where the paper is silent: hl2 = 64, band tbs = 2, last control point free
(``last_ctrl_point_on_const = False``).
"""

from __future__ import annotations

from dataclasses import replace

from hypermpc.models.car import SINGLE_TRACK
from hypermpc.predictors import (
    HyperDynamicsConfig,
    HyperPMConfig,
    PredictorSpec,
    ResidualConfig,
)
from hypermpc.systems.f1tenth.data import (
    F1TENTH_HISTORY,
    F1TENTH_HORIZON,
    F1TENTH_SPLIT,
    F1TENTH_STRIDE,
    load_f1tenth,
)
from hypermpc.systems.registry import ExperimentPreset, SystemDef, register_system
from hypermpc.training.trainer import TrainConfig

__all__ = ["F1TENTH_SYSTEM", "PAPER_CAR_TABLE"]

PAPER_CAR_TABLE = {
    "const_s": {"error": 0.0240, "improvement": 0.0},
    "const_l": {"error": 0.0177, "improvement": 26.25},
    "hd_s": {"error": 0.0501, "improvement": -108.75},
    "hd_l": {"error": 0.0137, "improvement": 42.92},
    "res": {"error": 0.0091, "improvement": 62.08},
    "hyperpm": {"error": 0.0123, "improvement": 48.75},
    "hyperpm_eac": {"error": 0.0147, "improvement": 38.75},
}
"""The paper's F1TENTH prediction table (and the EAC ablation); improvements vs const_s."""

_HYPERPM = HyperPMConfig(n_control_points=8, gru_size=16, features=32, hidden2=64,
                         delta_max=0.5, sigma_robust=0.5, band=2, last_point_on_const=False)

PAPER_PREDICTORS = (
    PredictorSpec("const_l", "long", 128, init_from=None),
    PredictorSpec("const_s", "single", 256, init_from=None),
    PredictorSpec("hd_s", "single", 256, architecture=HyperDynamicsConfig(16, 128)),
    PredictorSpec("hd_l", "long", 256, architecture=HyperDynamicsConfig(16, 128)),
    PredictorSpec("res", "long", 128,
                  architecture=ResidualConfig(hidden=(64,), outputs=(0, 1, 2))),
    PredictorSpec("hyperpm", "long", 128, n_reg=0.2, architecture=_HYPERPM),
    PredictorSpec("hyperpm_eac", "long", 128, n_reg=0.2,
                  architecture=replace(_HYPERPM, use_planned_controls=False)),
)

_WINDOWS = dict(history=F1TENTH_HISTORY, horizon=F1TENTH_HORIZON, stride_train=F1TENTH_STRIDE,
                stride_val=F1TENTH_STRIDE, stride_test=F1TENTH_STRIDE)

PAPER = ExperimentPreset(name="paper", train=TrainConfig(epochs=2000),
                         predictors=PAPER_PREDICTORS, n_episodes=0, **_WINDOWS)

QUICK = ExperimentPreset(
    name="quick", train=TrainConfig(epochs=200, lr=5e-3, lr_schedule="cosine"),
    predictors=PAPER_PREDICTORS, n_episodes=0,
    steps={"const_l": (60, None), "const_s": (60, None), "hd_s": (60, None)}, **_WINDOWS)
"""The paper's architectures and windows with 200 epochs (the ten training runs give
≈ 2300 windows: ≈ 18 steps per epoch at batch 128, 9 at 256) instead of 2000, and a
cosine learning-rate decay from 5e-3."""

TINY = ExperimentPreset(
    name="tiny", train=TrainConfig(epochs=2, steps_per_epoch=3, lr=2e-3),
    predictors=tuple(replace(s, batch_size=16) for s in PAPER_PREDICTORS), n_episodes=0,
    **_WINDOWS)
"""For tests: a handful of steps."""

F1TENTH_SYSTEM = register_system(SystemDef(
    name="f1tenth", model=SINGLE_TRACK, state_weights=(1.0, 1.0, 1.0),
    presets={"quick": QUICK, "paper": PAPER, "tiny": TINY}, generate=None,
    reference="const_s",
    paper_prediction={k: v["error"] for k, v in PAPER_CAR_TABLE.items()},
    fixed_split=F1TENTH_SPLIT,
    load_data=lambda path, min_length: load_f1tenth(path, min_length=min_length),
))
