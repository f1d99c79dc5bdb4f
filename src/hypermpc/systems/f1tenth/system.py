"""The F1TENTH car on the real logs (the paper's car tables): the system declaration.

Paper settings (appendix D.3 and Tables 15–18; the authors' code where they are silent, e.g.
the state weights): history 50, horizon 85
samples at 100 Hz, stride 5, state weights [v_x, v_y, r] = 1; HyperPM 8 control points,
GRU 16, 32 features, σ_robust 0.5, n_reg 0.2, Δ_max 0.5; HD GRU 16 + 2×128; res 1×64.
Besides the paper's seven predictors every preset trains the σ_robust ablation (HyperPM
with σ_robust 0.05 and 0.2, named ``hyperpm_sigma0.05`` and ``hyperpm_sigma0.2``). The
quick preset and every difference from the paper are explained in ``docs/f1tenth.md``.
"""

from __future__ import annotations

from dataclasses import replace

from hypermpc.experiment import Check, DataSource, PaperPredictors, Preset, System, tiny_preset
from hypermpc.experiment.sections import deterioration_pct
from hypermpc.models.car import SINGLE_TRACK
from hypermpc.predictors import HyperDynamicsConfig, HyperPMConfig, ResidualConfig
from hypermpc.systems.f1tenth import report
from hypermpc.systems.f1tenth.data import (
    F1TENTH_HISTORY,
    F1TENTH_HORIZON,
    F1TENTH_SPLIT,
    F1TENTH_STRIDE,
    find_default_csv,
    load_f1tenth,
)
from hypermpc.systems.f1tenth.report import select_illustration_windows
from hypermpc.training import TrainConfig

__all__ = ["F1TENTH_SYSTEM", "PAPER_CAR_TABLE", "CAR_NETWORKS", "SIGMA_ABLATION",
           "deterioration_pct", "select_illustration_windows"]

PAPER_CAR_TABLE = {
    "const_s": (0.0240, 0.0), "const_l": (0.0177, 26.25), "hd_s": (0.0501, -108.75),
    "hd_l": (0.0137, 42.92), "res": (0.0091, 62.08), "hyperpm": (0.0123, 48.75),
    "hyperpm_eac": (0.0147, 38.75)}
"""The paper's car prediction table (and the EAC ablation): error, improvement vs const_s."""
PAPER_SIGMA_TABLE = {0.5: (0.0084228, 0.01168), 0.2: (0.0070832, 0.010384),
                     0.05: (0.0062105, 0.010678)}
"""The paper's σ_robust table: prediction loss on the train and validation sets."""

_HYPERPM = HyperPMConfig(n_control_points=8, gru_size=16, features=32, hidden2=64,
                         delta_max=0.5, sigma_robust=0.5, band=2, last_point_on_const=False)
SIGMA_ABLATION = {s: "hyperpm" if s == _HYPERPM.sigma_robust else f"hyperpm_sigma{s:g}"
                  for s in (0.05, 0.2, 0.5)}
"""σ_robust -> run name (0.5, the paper's choice, is ``hyperpm``). The name only labels the
run: :func:`hypermpc.predictors.build_predictor` builds the architecture."""

CAR_NETWORKS = PaperPredictors(_HYPERPM, hd_s=HyperDynamicsConfig(16, 128),
                              hd_l=HyperDynamicsConfig(16, 128),
                              res=ResidualConfig((64,), (0, 1, 2)), n_reg=0.2,
                              batch_sizes={"hd_l": 256})
"""The paper's car networks (appendix D.3), also those of the simulated car (racing)."""
_SIGMA_RUNS = tuple(replace(CAR_NETWORKS.spec("hyperpm"), name=n,
                            architecture=replace(_HYPERPM, sigma_robust=s))
                    for s, n in SIGMA_ABLATION.items() if n != "hyperpm")
# Training order: const_l first (the others start from it), the HyperPM-sized runs early.
_PREDICTORS = CAR_NETWORKS.specs(("const_l", "const_s", "hyperpm",
                                  *(s.name for s in _SIGMA_RUNS), "hd_l", "hyperpm_eac",
                                  "res", "hd_s"), others=_SIGMA_RUNS)
_WINDOWS = dict(history=F1TENTH_HISTORY, horizon=F1TENTH_HORIZON, stride_train=F1TENTH_STRIDE,
                stride_val=F1TENTH_STRIDE, stride_test=F1TENTH_STRIDE, n_episodes=0)
PAPER = Preset("paper", train=TrainConfig(epochs=2000), predictors=_PREDICTORS, **_WINDOWS)
QUICK = Preset("quick", train=TrainConfig(epochs=120, lr=5e-3, lr_schedule="cosine"),
               predictors=_PREDICTORS,
               steps={"const_l": (60, None), "const_s": (60, None), "hd_s": (60, None)},
               **_WINDOWS)
"""The paper's architectures and windows; 120 epochs (60 for the cheap models), cosine decay."""
TINY = tiny_preset(QUICK)
"""For tests: a handful of steps."""

F1TENTH_SYSTEM = System(
    name="f1tenth", title="F1TENTH — long-horizon prediction on the real logs",
    model=SINGLE_TRACK, state_weights=(1.0, 1.0, 1.0),
    presets={"quick": QUICK, "paper": PAPER, "tiny": TINY},
    data=DataSource(load=lambda path, min_length: load_f1tenth(path, min_length=min_length),
                    fixed_split=F1TENTH_SPLIT, default_path=find_default_csv,
                    help="the F1TENTH log CSV (../shared/data/f1tenth/lab_rss1_test.csv)"),
    paper={n: {"error": e, "improvement": i} for n, (e, i) in PAPER_CAR_TABLE.items()},
    paper_title="\"Long-horizon prediction error for F1TENTH car\"; the EAC ablation for "
    "`hyperpm_eac`",
    description="The real F1TENTH driving logs with the data README's fixed split by run.",
    checks=(Check("hyperpm", "<=", 0.85, "const_l", paper=0.695),
            Check("hd_s", ">", 1.0, "const_s", paper=2.088),
            Check("hyperpm", "<", 1.0, "hyperpm_eac", paper=0.837)),
    sections=report.sections({n: e for n, (e, _) in PAPER_CAR_TABLE.items()}, SIGMA_ABLATION,
                             PAPER_SIGMA_TABLE),
    prediction_figures=report.FIGURES, proposed="hyperpm", docs="docs/f1tenth.md")
