"""Experiment systems: model, loss weights, presets and data source of each system."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from hypermpc.models import DynamicsModel
from hypermpc.predictors import PredictorSpec
from hypermpc.training.trainer import TrainConfig

__all__ = ["ExperimentPreset", "SystemDef", "SYSTEMS", "get_system", "register_system"]


@dataclass(frozen=True)
class ExperimentPreset:
    """Data windows, optimisation and predictor settings of one preset (quick / paper).

    Attributes:
        name: preset name.
        history: T_o, history samples.
        horizon: H, predicted states per window (including the initial one).
        stride_train, stride_val, stride_test: window strides per split.
        train: optimisation settings shared by all predictors.
        predictors: the predictor specs, in training order (``const_l`` before the models
            initialised from it).
        steps: optional per-predictor cap of mini-batches per epoch and epochs,
            ``name -> (epochs, steps_per_epoch)``.
        n_episodes: episodes to generate (simulated systems).
        split_seed: seed of the 70/20/10 split by episode.
    """

    name: str
    history: int
    horizon: int
    stride_train: int
    stride_val: int
    stride_test: int
    train: TrainConfig
    predictors: tuple[PredictorSpec, ...]
    steps: dict[str, tuple[int, int | None]] = field(default_factory=dict)
    n_episodes: int = 360
    split_seed: int = 42

    def spec(self, name: str) -> PredictorSpec:
        for s in self.predictors:
            if s.name == name:
                return s
        raise KeyError(f"preset {self.name!r} has no predictor {name!r}; it has "
                       f"{[s.name for s in self.predictors]}")

    def train_config(self, name: str, epochs: int | None = None, seed: int | None = None
                     ) -> TrainConfig:
        from dataclasses import replace

        cfg = self.train
        if name in self.steps:
            ep, steps = self.steps[name]
            cfg = replace(cfg, epochs=ep, steps_per_epoch=steps)
        if epochs is not None:
            cfg = replace(cfg, epochs=epochs)
        if seed is not None:
            cfg = replace(cfg, seed=seed)
        return cfg


@dataclass(frozen=True)
class SystemDef:
    """One experiment system.

    Attributes:
        name: CLI name.
        model: the analytic model trained on its data.
        state_weights: loss/metric weight per state.
        presets: preset name -> :class:`ExperimentPreset`.
        generate: ``generate(out_dir, n_episodes, seed, **options) -> Path`` for simulated
            systems, None for systems with real logs only.
        reference: the predictor the improvement is measured against.
        paper_prediction: the paper's prediction errors by predictor name.
        fixed_split: episode ids per split (``train``/``val``/``test``) for datasets with a
            published split; None splits 70/20/10 by episode with the preset's seed.
        load_data: ``load_data(path, min_length) -> Dataset`` for systems whose logs come
            in a fixed format without a schema file (the F1TENTH CSV); None: ``path`` is a
            dataset folder or schema file (SPEC §8).
    """

    name: str
    model: DynamicsModel
    state_weights: tuple[float, ...]
    presets: dict[str, ExperimentPreset]
    generate: Callable | None = None
    reference: str = "const_s"
    paper_prediction: dict[str, float] = field(default_factory=dict)
    fixed_split: dict[str, list[str]] | None = None
    load_data: Callable | None = None

    def preset(self, name: str) -> ExperimentPreset:
        try:
            return self.presets[name]
        except KeyError:
            raise KeyError(f"system {self.name!r} has no preset {name!r}; choose one of "
                           f"{sorted(self.presets)}") from None


SYSTEMS: dict[str, SystemDef] = {}


def register_system(system: SystemDef) -> SystemDef:
    SYSTEMS[system.name] = system
    return system


def get_system(name: str) -> SystemDef:
    # The system modules register themselves on import (cached after the first call);
    # import all of them, not only when SYSTEMS is empty: importing one directly elsewhere
    # must not hide the others.
    import hypermpc.systems.f1tenth.experiment  # noqa: F401
    import hypermpc.systems.pendulum.experiment  # noqa: F401
    try:
        return SYSTEMS[name]
    except KeyError:
        raise KeyError(f"unknown system {name!r}; available: {sorted(SYSTEMS)}") from None
