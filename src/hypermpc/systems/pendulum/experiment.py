"""The pendulum-with-backlash prediction experiment: presets and data generation.

Paper settings (appendix tables; reference §2.5 and §3 for what the tables do not say):
history 50 samples, horizon 250 samples at 100 Hz, strides 5 (train) / 50 (validation),
2000 epochs, AdamW 5e-4, state weights [q: 1, dq: 1].
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from hypermpc.data import DatasetSchema, Episode, save_dataset
from hypermpc.models import PENDULUM
from hypermpc.predictors import (
    HyperDynamicsConfig,
    HyperPMConfig,
    PredictorSpec,
    ResidualConfig,
)
from hypermpc.systems.registry import ExperimentPreset, SystemDef, register_system
from hypermpc.training.trainer import TrainConfig

__all__ = ["PENDULUM_SYSTEM", "generate_pendulum_data", "PAPER_TABLE1"]

PAPER_TABLE1 = {
    "const_s": {"error": 0.670, "improvement": 0.00, "cost": "105.57 ± 10.96", "success": 0.0,
                "failures": 0.05},
    "const_l": {"error": 0.588, "improvement": 12.23, "cost": "106.17 ± 1.92", "success": 0.0,
                "failures": 0.15},
    "hd_s": {"error": 28.766, "improvement": -4195.94, "cost": "115.54 ± 10.08",
             "success": 0.0, "failures": 0.45},
    "hd_l": {"error": 0.626, "improvement": 6.51, "cost": "85.92 ± 0.54", "success": 0.0,
             "failures": 0.95},
    "oracle": {"error": None, "improvement": None, "cost": "94.10 ± 1.24", "success": 0.0,
               "failures": 0.0},
    "res": {"error": 0.618, "improvement": 7.77, "cost": None, "success": None,
            "failures": None},
    "hyperpm": {"error": 0.447, "improvement": 33.19, "cost": "34.98 ± 7.21", "success": 1.0,
                "failures": 0.0},
    "hyperpm_eac": {"error": 0.475, "improvement": 29.11, "cost": None, "success": None,
                    "failures": None},
}
"""The paper's Table 1 (and the EAC ablation table for ``hyperpm_eac``)."""

_HYPERPM = HyperPMConfig(n_control_points=25, gru_size=4, features=8, hidden2=64,
                         delta_max=1.0, sigma_robust=0.2, band=3, last_point_on_const=True)

PAPER_PREDICTORS = (
    PredictorSpec("const_l", "long", 128, init_from=None),
    PredictorSpec("const_s", "single", 256, init_from=None),
    PredictorSpec("hd_s", "single", 256, architecture=HyperDynamicsConfig(4, 512)),
    PredictorSpec("hd_l", "long", 128, architecture=HyperDynamicsConfig(32, 128)),
    PredictorSpec("res", "long", 128, architecture=ResidualConfig(hidden=(16,), outputs=(1,))),
    PredictorSpec("hyperpm", "long", 128, n_reg=0.05, architecture=_HYPERPM),
    PredictorSpec("hyperpm_eac", "long", 128, n_reg=0.05,
                  architecture=replace(_HYPERPM, use_planned_controls=False)),
)
"""Paper appendix tables: HyperPM (25 points, GRU 4, 8 features, σ 0.2, n_reg 0.05, Δ_max 1,
batch 128, tanh); HD_l (GRU 32, 2×128, batch 128); HD_s (GRU 4, 2×512, batch 256); res
(1×16 tanh). Not in the tables, from the reference code: hl2 = 64, band tbs = 3, last point
on θ_const; constant models' batch sizes (256 single-step, 128 long)."""

PAPER = ExperimentPreset(
    name="paper", history=50, horizon=250, stride_train=5, stride_val=50, stride_test=25,
    train=TrainConfig(epochs=2000), predictors=PAPER_PREDICTORS, n_episodes=360)

_QUICK_HYPERPM = replace(_HYPERPM, gru_size=16)

QUICK = ExperimentPreset(
    name="quick", history=50, horizon=250, stride_train=5, stride_val=50, stride_test=25,
    train=TrainConfig(epochs=40, steps_per_epoch=200, lr=5e-3, lr_schedule="cosine"),
    predictors=tuple(
        replace(s, architecture=replace(_QUICK_HYPERPM,
                                        use_planned_controls=s.architecture.use_planned_controls))
        if s.name in ("hyperpm", "hyperpm_eac") else s for s in PAPER_PREDICTORS),
    n_episodes=360,
    steps={"const_l": (12, 100), "const_s": (15, 200), "hd_s": (15, 200)})
"""The paper's data, architectures and horizon with far fewer optimisation steps: every
long-horizon network model (``hd_l``, ``res``, ``hyperpm``, ``hyperpm_eac``) gets the same
8000 steps; ``const_l`` (5 numbers) converges in 1200; the single-step models get 3000 cheap
steps. A cosine decay from 5e-3 replaces the paper's constant 5e-4 so the short runs settle.

One architecture change, chosen on the validation split as the paper chose its
hyper-parameters: HyperPM's GRU has 16 units instead of 4. With 8000 steps the paper's
GRU 4 reached a validation error of 0.65 (0.55 after 16000 steps), GRU 16 reached 0.39
(``hd_l``: 0.58–0.60); the 4-unit history encoder learns too slowly for a short run.
"""

TINY = ExperimentPreset(
    name="tiny", history=20, horizon=40, stride_train=20, stride_val=40, stride_test=40,
    train=TrainConfig(epochs=2, steps_per_epoch=5, lr=2e-3),
    predictors=tuple(replace(s, batch_size=16) for s in PAPER_PREDICTORS), n_episodes=12)
"""For tests: a few episodes, a short horizon, a handful of steps."""


def generate_pendulum_data(out_dir: str | Path, n_episodes: int = 360, seed: int = 0, *,
                           backlash: bool = True, episode_s: float = 10.0,
                           n_threads: int | None = None, bang_bang_episodes: int = 0) -> Path:
    """Simulate episodes with the MuJoCo pendulum and save them in the user-data format.

    Args:
        out_dir: target folder (``episodes.parquet`` + ``schema.json``).
        n_episodes: number of 10 s episodes (paper: 360).
        seed: seed of controls and initial states.
        backlash: False gives the no-backlash variant (sanity check: ``const_l`` ~ 0 error).
        episode_s: episode length (s).
        n_threads: simulation threads (default: all cores).
        bang_bang_episodes: this many more episodes with MPC-like bang-bang torques (ids
            ``bang_bang_<k>``; not in the paper, see :func:`~hypermpc.systems.pendulum.sim.
            generate_episodes`).
    """
    from hypermpc.systems.pendulum.sim import generate_episodes

    data = generate_episodes(n_episodes, seed, backlash_deg=15.0 if backlash else None,
                             episode_s=episode_s, n_threads=n_threads,
                             bang_bang_episodes=bang_bang_episodes)
    ids = [f"episode_{k}" for k in range(n_episodes)]
    ids += [f"bang_bang_{k}" for k in range(bang_bang_episodes)]
    episodes = [
        Episode(id=ids[k], t=data["t"],
                states=np.stack([data["q"][k], data["dq"][k]], axis=-1),
                controls=data["tau"][k][:, None],
                extras={"backlash": data["backlash"][k], "dbacklash": data["dbacklash"][k],
                        "contact": data["contact"][k]})
        for k in range(len(ids))
    ]
    schema = DatasetSchema(
        model="pendulum", sample_time=float(data["t"][1] - data["t"][0]),
        states={"q": "q", "dq": "dq"}, controls={"tau": "tau"},
        extras={"backlash": "backlash", "dbacklash": "dbacklash", "contact": "contact"},
        units={"q": "rad", "dq": "rad/s", "tau": "N m", "backlash": "rad",
               "dbacklash": "rad/s", "contact": "-"},
    )
    return save_dataset(out_dir, episodes, schema)


PENDULUM_SYSTEM = register_system(SystemDef(
    name="pendulum", model=PENDULUM, state_weights=(1.0, 1.0),
    presets={"quick": QUICK, "paper": PAPER, "tiny": TINY},
    generate=generate_pendulum_data, reference="const_s",
    paper_prediction={k: v["error"] for k, v in PAPER_TABLE1.items() if v["error"]},
))
