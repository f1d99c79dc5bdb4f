"""The default system of a bare dynamics model: your data, the paper's predictors, presets.

``hypermpc train my_model.py:CART --model const_l --data logs/ ...`` needs no system
module: the model gets every predictor of the paper with mid-sized networks, the
prediction error weighted equally over its states, and three presets (``quick``,
``paper``, ``tiny``) with windows of 25 history + 50 predicted samples.
"""

from __future__ import annotations

from hypermpc.experiment.presets import PaperPredictors, Preset, tiny_preset
from hypermpc.experiment.system import DataSource, System
from hypermpc.models import DynamicsModel
from hypermpc.predictors import HyperDynamicsConfig, HyperPMConfig, PredictorSpec, ResidualConfig
from hypermpc.training.config import TrainConfig

__all__ = ["default_system", "default_predictors"]


def default_predictors(model: DynamicsModel) -> tuple[PredictorSpec, ...]:
    """The paper's seven predictors for ``model``, in training order."""
    hyperpm = HyperPMConfig(n_control_points=10, gru_size=16, features=16, hidden2=64,
                            delta_max=0.5, sigma_robust=0.2, band=2, last_point_on_const=False)
    return PaperPredictors(hyperpm, hd_s=HyperDynamicsConfig(16, 64),
                           hd_l=HyperDynamicsConfig(16, 64),
                           res=ResidualConfig(hidden=(32,), outputs=tuple(range(model.nx)))
                           ).specs()


def default_system(model: DynamicsModel, source: str | None = None) -> System:
    """A system for ``model`` whose data are the user's dataset (schema + logs)."""
    predictors = default_predictors(model)
    windows = dict(history=25, horizon=50, stride_train=5, stride_val=10, stride_test=10)
    quick = Preset("quick", train=TrainConfig(epochs=30, lr=5e-3, lr_schedule="cosine"),
                   predictors=predictors, n_episodes=0, **windows)
    presets = {
        "quick": quick,
        "paper": Preset("paper", train=TrainConfig(epochs=2000), predictors=predictors,
                        n_episodes=0, **windows),
        "tiny": tiny_preset(quick, history=5, horizon=10),
    }
    return System(name=model.name, title=f"{model.name} — long-horizon prediction",
                  model=model, state_weights=(1.0,) * model.nx, presets=presets,
                  data=DataSource(), description=model.description, source=source,
                  proposed="hyperpm")
