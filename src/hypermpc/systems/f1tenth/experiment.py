"""The F1TENTH long-horizon prediction experiment on the real logs: presets and registration.

Paper settings (appendix tables; reference §5.7 for the rest): history 50 samples, horizon
85 samples at 100 Hz, stride 5, state weights [v_x: 1, v_y: 1, r: 1]; HyperPM with 8 control
points, GRU 16, 32 features per control point, σ_robust 0.5, n_reg 0.2, Δ_max 0.5, batch 128;
HD_l and HD_s GRU 16 + 2×128, batch 256; res one hidden layer of 64 (tanh). From the
reference code where the paper is silent: hl2 = 64, band tbs = 2, last control point free
(``last_ctrl_point_on_const = False``).

Besides the paper's seven predictors every preset trains the σ_robust ablation (paper,
"Impact of the σ_robust hyperparameter"): HyperPM with σ_robust 0.05 and 0.2 under the
names ``hyperpm_sigma0.05`` and ``hyperpm_sigma0.2`` (the run directory and the name in
``results.json``); σ_robust 0.5 is ``hyperpm`` itself. The name only labels the run:
:func:`hypermpc.predictors.build_predictor` dispatches on the architecture
(:class:`~hypermpc.predictors.HyperPMConfig`), never on the name.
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

__all__ = ["F1TENTH_SYSTEM", "PAPER_CAR_TABLE", "PAPER_SIGMA_TABLE", "SIGMA_ABLATION",
           "sigma_run_name"]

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

PAPER_SIGMA_TABLE = {
    0.5: {"train": 0.0084228, "val": 0.01168},
    0.2: {"train": 0.0070832, "val": 0.010384},
    0.05: {"train": 0.0062105, "val": 0.010678},
}
"""The paper's σ_robust table (F1TENTH prediction loss on the train and validation sets)."""

_HYPERPM = HyperPMConfig(n_control_points=8, gru_size=16, features=32, hidden2=64,
                         delta_max=0.5, sigma_robust=0.5, band=2, last_point_on_const=False)


def sigma_run_name(sigma: float) -> str:
    """Run name of the σ_robust ablation member with this σ (``hyperpm`` for the default)."""
    return "hyperpm" if sigma == _HYPERPM.sigma_robust else f"hyperpm_sigma{sigma:g}"


SIGMA_ABLATION = {sigma: sigma_run_name(sigma) for sigma in (0.05, 0.2, 0.5)}
"""σ_robust -> run name of the ablation (0.5, the paper's choice, is ``hyperpm``)."""

_HYPERPM_SPEC = PredictorSpec("hyperpm", "long", 128, n_reg=0.2, architecture=_HYPERPM)

# Order = training order: const_l first (the others start from it); the HyperPM-sized runs
# before the cheaper ones so that the two training processes finish together.
PAPER_PREDICTORS = (
    PredictorSpec("const_l", "long", 128, init_from=None),
    PredictorSpec("const_s", "single", 256, init_from=None),
    _HYPERPM_SPEC,
    *(replace(_HYPERPM_SPEC, name=name,
              architecture=replace(_HYPERPM, sigma_robust=sigma))
      for sigma, name in SIGMA_ABLATION.items() if name != "hyperpm"),
    PredictorSpec("hd_l", "long", 256, architecture=HyperDynamicsConfig(16, 128)),
    PredictorSpec("hyperpm_eac", "long", 128, n_reg=0.2,
                  architecture=replace(_HYPERPM, use_planned_controls=False)),
    PredictorSpec("res", "long", 128,
                  architecture=ResidualConfig(hidden=(64,), outputs=(0, 1, 2))),
    PredictorSpec("hd_s", "single", 256, architecture=HyperDynamicsConfig(16, 128)),
)

_WINDOWS = dict(history=F1TENTH_HISTORY, horizon=F1TENTH_HORIZON, stride_train=F1TENTH_STRIDE,
                stride_val=F1TENTH_STRIDE, stride_test=F1TENTH_STRIDE)

PAPER = ExperimentPreset(name="paper", train=TrainConfig(epochs=2000),
                         predictors=PAPER_PREDICTORS, n_episodes=0, **_WINDOWS)

QUICK = ExperimentPreset(
    name="quick", train=TrainConfig(epochs=120, lr=5e-3, lr_schedule="cosine"),
    predictors=PAPER_PREDICTORS, n_episodes=0,
    steps={"const_l": (60, None), "const_s": (60, None), "hd_s": (60, None)}, **_WINDOWS)
"""The paper's architectures and windows with 120 epochs (60 for ``const_l``, ``const_s``,
``hd_s``) instead of 2000, and a cosine learning-rate decay from 5e-3. The ten training runs
give ≈ 2200 windows: 17 steps per epoch at batch 128, 8 at 256.

120 rather than the 200 epochs of the first F1TENTH numbers so that all nine runs (the
paper's seven predictors and the two extra σ_robust runs, all HyperPM runs on the same
schedule so the σ comparison is fair) fit in the 20-minute budget on 2 CPU cores. Measured
on the validation runs only (seed 0): best validation error 0.00796 → 0.00808 for
``hyperpm`` and 0.00829 → 0.00879 for ``hd_l`` when going from 200 to 120 epochs."""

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
