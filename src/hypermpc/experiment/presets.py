"""Presets: the data windows, optimisation and predictors a system trains, and the overrides
a run or a sweep may apply to them.

The paper's seven predictors are the same for every system up to their networks
(:class:`PaperPredictors`), and the ``tiny`` preset of the tests is a quick preset cut down
(:func:`tiny_preset`): both are written once here, each system declares only what differs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from hypermpc.errors import ConfigError
from hypermpc.experiment._choice import choose
from hypermpc.predictors import (
    HyperDynamicsConfig,
    HyperPMConfig,
    PredictorSpec,
    ResidualConfig,
)
from hypermpc.training.config import TrainConfig

__all__ = ["Preset", "TRAIN_FIELDS", "WINDOW_FIELDS", "with_window", "sweep_fields",
           "with_override", "PAPER_PREDICTORS", "PaperPredictors", "TINY_TRAIN", "tiny_preset"]


@dataclass(frozen=True)
class Preset:
    """Data windows, optimisation and predictor settings of one preset (quick / paper / ...).

    Attributes:
        name: preset name.
        history: T_o, history samples.
        horizon: H, predicted states per window (including the initial one).
        stride_train, stride_val, stride_test: window strides per split.
        train: optimisation settings shared by all predictors.
        predictors: the predictor specs, in training order (a model before the models
            initialised from it).
        steps: per-predictor ``(epochs, steps_per_epoch)`` overriding ``train``.
        n_episodes: episodes to generate (simulated systems).
        split_seed: seed of the 70/20/10 split by episode.
        extras: variants trained by name (``hypermpc train --model NAME``) but not by
            ``reproduce`` (e.g. an ablation measured once; ``docs/`` says with what).
    """

    name: str
    history: int
    horizon: int
    stride_train: int
    stride_val: int
    stride_test: int
    train: TrainConfig
    predictors: tuple[PredictorSpec, ...]
    steps: Mapping[str, tuple[int, int | None]] = field(default_factory=dict)
    n_episodes: int = 360
    split_seed: int = 42
    extras: tuple[PredictorSpec, ...] = ()

    def __post_init__(self) -> None:
        specs = self.predictors + self.extras
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"preset {self.name!r}: duplicate predictor names {names}")
        for i, s in enumerate(specs):
            if s.init_from is not None and s.init_from not in names[:i]:
                raise ValueError(f"preset {self.name!r}: {s.name!r} starts from "
                                 f"{s.init_from!r}, which must come before it")

    @property
    def names(self) -> tuple[str, ...]:
        """The predictors ``reproduce`` trains."""
        return tuple(s.name for s in self.predictors)

    @property
    def all_names(self) -> tuple[str, ...]:
        """Those and the extras (every name ``train`` accepts)."""
        return self.names + tuple(s.name for s in self.extras)

    def spec(self, name: str) -> PredictorSpec:
        for s in self.predictors + self.extras:
            if s.name == name:
                return s
        return choose("predictor", name, self.all_names, f"preset {self.name!r}")

    def stride(self, split: str) -> int:
        return {"train": self.stride_train, "val": self.stride_val,
                "test": self.stride_test}[split]

    def train_config(self, name: str, epochs: int | None = None, seed: int | None = None
                     ) -> TrainConfig:
        """The optimisation settings of predictor ``name`` (with overrides)."""
        config = self.train
        if name in self.steps:
            ep, steps = self.steps[name]
            config = replace(config, epochs=ep, steps_per_epoch=steps)
        if epochs is not None:
            config = replace(config, epochs=epochs)
        if seed is not None:
            config = replace(config, seed=seed)
        return config


TRAIN_FIELDS = ("lr", "weight_decay", "clip", "epochs", "freeze_theta_const")
"""Optimisation settings a run may override (:func:`with_override`)."""
WINDOW_FIELDS = ("history",)
"""Window settings of the preset a run may override (:func:`with_window`): the history
length T_o the predictor reads."""


def with_window(preset: Preset, override: dict | None) -> Preset:
    """``preset`` with the :data:`WINDOW_FIELDS` of ``override`` set.

    Raises:
        ConfigError: a history shorter than 2 samples.
    """
    window = {k: v for k, v in (override or {}).items() if k in WINDOW_FIELDS}
    if "history" in window and int(window["history"]) < 2:
        raise ConfigError(f"--set history: at least 2 samples, got {window['history']}")
    return dataclasses.replace(preset, **window) if window else preset


def sweep_fields(spec: PredictorSpec) -> dict[str, Any]:
    """Every setting of ``spec`` a sweep can vary, with its current value."""
    fields = {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)
              if isinstance(getattr(spec, f.name), int | float) and f.name != "name"}
    if dataclasses.is_dataclass(spec.architecture):
        fields.update({f.name: getattr(spec.architecture, f.name)
                       for f in dataclasses.fields(spec.architecture)
                       if isinstance(getattr(spec.architecture, f.name), int | float)})
    return fields


def with_override(spec: PredictorSpec, train: TrainConfig, field: str, value: Any
                  ) -> tuple[PredictorSpec, TrainConfig]:
    """``spec`` and ``train`` with ``field`` set to ``value``.

    Raises:
        ConfigError: ``field`` is not a setting of this predictor (the message lists them).
    """
    if field in TRAIN_FIELDS:
        return spec, dataclasses.replace(train, **{field: value})
    if field in WINDOW_FIELDS:  # the preset's, set by with_window
        return spec, train
    own = {f.name for f in dataclasses.fields(spec)}
    if field in own and field in sweep_fields(spec):
        return dataclasses.replace(spec, **{field: value}), train
    if dataclasses.is_dataclass(spec.architecture) and field in sweep_fields(spec):
        arch = dataclasses.replace(spec.architecture, **{field: value})
        return dataclasses.replace(spec, architecture=arch), train
    raise ConfigError(f"--set {field}: {spec.name} has no such setting; choose one of "
                      f"{sorted([*sweep_fields(spec), *TRAIN_FIELDS, *WINDOW_FIELDS])}")


PAPER_PREDICTORS = ("const_l", "const_s", "hd_s", "hd_l", "res", "hyperpm", "hyperpm_eac")
"""The paper's seven predictors in training order (``const_l`` first: the others start
from its θ)."""
_ONE_STEP = ("const_s", "hd_s")
"""The predictors trained on the one-step loss (the others by BPTT over the horizon)."""
_BATCH = {"long": 128, "single": 256}
"""Batch sizes of the long-horizon and the one-step predictors (the paper's tables; the
authors' code for the constant models)."""


@dataclass(frozen=True)
class PaperPredictors:
    """A system's networks for the paper's seven predictors (its appendix tables).

    What is the same for every system is written here once: the one-step (``const_s``,
    ``hd_s``) and long-horizon modes, the batch sizes, that the constant models start from
    the model's nominal θ and the others from ``const_l``'s, and that ``hyperpm_eac`` is
    HyperPM without the planned controls (the EAC ablation).

    Attributes:
        hyperpm: HyperPM's network.
        hd_s, hd_l: the HyperDynamics networks of the one-step and the long-horizon
            variant (None: the system does not train that variant).
        res: the residual network (None: not trained).
        n_reg: HyperPM's L1 penalty on the deviations (both HyperPM variants).
        batch_sizes: predictor -> its batch size where it differs from the paper's.
        history_rates: the history networks (HyperDynamics and HyperPM) also read the
            history's sample-to-sample increments (``PredictorSpec.history_rates``; not in
            the paper).
    """

    hyperpm: HyperPMConfig
    hd_s: HyperDynamicsConfig | None = None
    hd_l: HyperDynamicsConfig | None = None
    res: ResidualConfig | None = None
    n_reg: float = 0.05
    batch_sizes: Mapping[str, int] = field(default_factory=dict)
    history_rates: bool = False

    def spec(self, name: str) -> PredictorSpec:
        """The specification of the paper's predictor ``name``.

        Raises:
            ValueError: ``name`` is not one of :data:`PAPER_PREDICTORS`, or its network was
                not given.
        """
        networks = {"hd_s": self.hd_s, "hd_l": self.hd_l, "res": self.res,
                    "hyperpm": self.hyperpm,
                    "hyperpm_eac": replace(self.hyperpm, use_planned_controls=False)}
        if name not in PAPER_PREDICTORS:
            raise ValueError(f"{name!r} is not a paper predictor; choose one of "
                             f"{PAPER_PREDICTORS} or declare its PredictorSpec")
        if name in networks and networks[name] is None:
            raise ValueError(f"PaperPredictors: give {name}= (its network) to train {name!r}")
        mode = "single" if name in _ONE_STEP else "long"
        options: dict[str, Any] = ({"init_from": None} if name.startswith("const_") else
                                   {"architecture": networks[name]})
        if name in ("hyperpm", "hyperpm_eac"):
            options["n_reg"] = self.n_reg
        if name in ("hd_s", "hd_l", "hyperpm", "hyperpm_eac"):
            options["history_rates"] = self.history_rates
        return PredictorSpec(name, mode, self.batch_sizes.get(name, _BATCH[mode]), **options)

    def specs(self, order: tuple[str, ...] = PAPER_PREDICTORS,
              others: tuple[PredictorSpec, ...] = ()) -> tuple[PredictorSpec, ...]:
        """The specifications named in ``order``: the paper's predictors and the system's
        own ``others`` (variants such as an ablation), in the training order given."""
        own = {s.name: s for s in others}
        return tuple(own[n] if n in own else self.spec(n) for n in order)


TINY_TRAIN = TrainConfig(epochs=2, steps_per_epoch=3, lr=2e-3)
"""The ``tiny`` presets' optimisation: a handful of steps, enough to run every code path."""


def tiny_preset(quick: Preset, *, train: TrainConfig = TINY_TRAIN, batch_size: int = 16,
                **changes) -> Preset:
    """The ``tiny`` preset of the tests, cut down from ``quick``.

    ``quick``'s predictors (or ``changes["predictors"]``) at batch ``batch_size``, trained
    with ``train`` and without per-predictor steps or extras; ``changes`` sets any other
    field (shorter windows, fewer episodes).
    """
    predictors = changes.pop("predictors", quick.predictors)
    return replace(quick, name="tiny", train=train, steps={}, extras=(),
                   predictors=tuple(replace(s, batch_size=batch_size) for s in predictors),
                   **changes)
