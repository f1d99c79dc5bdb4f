"""The typed configuration of a run directory (``config.json``), written and read here only.

A run directory holds ``config.json`` (:class:`RunConfig`: everything needed to rebuild the
predictor and to evaluate it on the right windows of the right data), ``best.eqx`` (the
weights selected on validation), ``history.json`` (per-epoch losses and the run's status)
and ``resume.eqx`` (optimiser and random-number state for ``--resume``).
"""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from hypermpc._io import atomic_write_json, read_json
from hypermpc.data import DataError, DatasetSchema, FutureControls
from hypermpc.errors import UserError
from hypermpc.models import DynamicsModel, ModelError, resolve_model
from hypermpc.models.registry import model_signature
from hypermpc.predictors import HistoryNormaliser, PredictorSpec
from hypermpc.training.config import TrainConfig

__all__ = ["CheckpointError", "RunConfig", "NormaliserConfig", "CONFIG_FILE", "FORMAT_VERSION"]

CONFIG_FILE = "config.json"
FORMAT_VERSION = 2
"""Version of the run-directory layout this hypermpc writes and reads (1: before 0.2)."""


class CheckpointError(UserError, RuntimeError):
    """A run directory is missing files, is corrupt, or was written by something else.

    Raised when a run is read (its configuration, history or weights) or before one is
    written over; the message names the file and says whether to retrain, ``--resume`` or
    ``--overwrite``.
    """


@dataclass(frozen=True)
class NormaliserConfig:
    """The scales of a :class:`~hypermpc.predictors.HistoryNormaliser` (fitted on training)."""

    angle_mask: tuple[bool, ...]
    state_scale: tuple[float, ...]
    control_scale: tuple[float, ...]
    feature_mask: tuple[bool, ...] | None = None
    rate_index: tuple[int, ...] = ()
    rate_scale: tuple[float, ...] | None = None

    @classmethod
    def of(cls, normaliser: HistoryNormaliser) -> NormaliserConfig:
        rates = normaliser.rate_scale
        return cls(tuple(normaliser.angle_mask),
                   tuple(np.asarray(normaliser.state_scale.value).tolist()),
                   tuple(np.asarray(normaliser.control_scale.value).tolist()),
                   tuple(normaliser.feature_mask), tuple(normaliser.rate_index),
                   None if rates is None else tuple(np.asarray(rates.value).tolist()))

    def build(self) -> HistoryNormaliser:
        return HistoryNormaliser(self.angle_mask, self.state_scale, self.control_scale,
                                 self.feature_mask, self.rate_index, self.rate_scale)


@dataclass(frozen=True)
class RunConfig:
    """What a run was trained on and how (``config.json``).

    Attributes:
        system: the experiment system's name.
        system_source: the reference it was loaded from (``file.py:NAME``) for a user's
            system, None for a registered one.
        model: the dynamics model's name.
        model_source: the reference of a user's model (None for built-in models).
        model_signature: names of its states, controls and parameters.
        preset: the preset's name.
        predictor: the predictor's spec.
        normaliser: history-feature scales fitted on the training split.
        history, horizon: T_o and H of the windows (samples).
        stride_test: stride of the evaluation windows (samples).
        sample_time: s.
        theta_init: the θ the predictor started from.
        init_run: the run directory θ_init came from (or None).
        weights_run: the trained run whose weights and normaliser this run started from
            (fine-tuning; None: a fresh network).
        train_future: the controls the training windows' horizon held: the applied ones,
            or the plans of closed-loop logs (:class:`~hypermpc.data.FutureControls`);
            validation and test windows always hold the applied ones.
        train: the optimisation settings.
        state_weights: loss and metric weight per state.
        schema: the dataset's schema.
        split: episode ids per split.
        data: the data's fingerprint (:func:`hypermpc.data.fingerprint.fingerprint`).
        environment: Python, platform and package versions of the training process.
    """

    system: str
    model: str
    model_signature: dict[str, list[str]]
    preset: str
    predictor: PredictorSpec
    normaliser: NormaliserConfig
    history: int
    horizon: int
    stride_test: int
    sample_time: float
    theta_init: tuple[float, ...]
    train: TrainConfig
    state_weights: tuple[float, ...]
    schema: DatasetSchema
    split: dict[str, tuple[str, ...]]
    data: dict[str, Any] = field(default_factory=dict)
    environment: dict[str, Any] = field(default_factory=dict)
    init_run: str | None = None
    weights_run: str | None = None
    train_future: FutureControls = FutureControls.APPLIED
    system_source: str | None = None
    model_source: str | None = None

    @property
    def name(self) -> str:
        """The predictor's name (``hyperpm``, ``hyperpm_sigma0.05``, ...)."""
        return self.predictor.name

    def resolve_model(self) -> DynamicsModel:
        """The dynamics model, imported from ``model_source`` if it is not registered."""
        try:
            return resolve_model(self.model, self.model_source, self.model_signature)
        except ModelError as exc:
            raise CheckpointError(str(exc)) from None

    def differences(self, other: RunConfig, keys: tuple[str, ...] | None = None
                    ) -> list[str]:
        """Fields (or ``keys``, ``a.b`` for nested ones) where ``other`` differs, as
        ``field: this → other`` lines."""
        mine, theirs = self.to_dict(), other.to_dict()
        out = []
        for key in keys or tuple(mine):
            out += _diff(key, _get(mine, key), _get(theirs, key))
        return out

    # --- (de)serialisation ----------------------------------------------------------------
    def to_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["predictor"] = self.predictor.to_dict()
        out["normaliser"] = asdict(self.normaliser)
        out["train"] = asdict(self.train)
        out["schema"] = self.schema.to_dict()
        return {"format_version": FORMAT_VERSION, **out}

    @classmethod
    def from_dict(cls, data: Any, source: str = CONFIG_FILE) -> RunConfig:
        """Validate and build; every problem raises :class:`CheckpointError` naming it."""
        if not isinstance(data, dict) or "format_version" not in data:
            raise CheckpointError(f"{source} is not a hypermpc run configuration; point at "
                                  "a folder written by `hypermpc train`")
        version = data["format_version"]
        if version != FORMAT_VERSION:
            older = isinstance(version, int) and version < FORMAT_VERSION
            raise CheckpointError(
                f"{source}: run-directory format {version!r}, this hypermpc reads format "
                f"{FORMAT_VERSION}; " + ("the run was written by an older hypermpc — retrain "
                                         "it (`hypermpc train ... --overwrite`)" if older else
                                         "upgrade hypermpc to read it"))
        names = {f.name for f in fields(cls)}
        required = {f.name for f in fields(cls)
                    if f.default is MISSING and f.default_factory is MISSING}
        missing = sorted(required - set(data))
        if missing:
            raise CheckpointError(f"{source}: missing {missing}; the file is incomplete — "
                                  "retrain the run")
        raw = {k: v for k, v in data.items() if k in names}
        try:
            raw["predictor"] = PredictorSpec.from_dict(raw["predictor"])
            raw["normaliser"] = NormaliserConfig(
                **{k: None if v is None else tuple(v) for k, v in raw["normaliser"].items()})
            raw["train"] = TrainConfig(**raw["train"])
            raw["schema"] = DatasetSchema.from_dict(raw["schema"], f"{source} (schema)")
            raw["split"] = {k: tuple(str(i) for i in v) for k, v in raw["split"].items()}
            for key in ("theta_init", "state_weights"):
                raw[key] = tuple(float(v) for v in raw[key])
            for key in ("history", "horizon", "stride_test"):
                raw[key] = int(raw[key])
            raw["sample_time"] = float(raw["sample_time"])
            raw["model_signature"] = {k: list(v) for k, v in raw["model_signature"].items()}
            if "train_future" in raw:
                raw["train_future"] = FutureControls(raw["train_future"])
        except (KeyError, TypeError, ValueError, AttributeError, DataError) as exc:
            raise CheckpointError(f"{source}: invalid run configuration ({exc}); retrain the "
                                  "run") from None
        return cls(**raw)

    def write(self, run_dir: str | Path) -> Path:
        return atomic_write_json(Path(run_dir) / CONFIG_FILE, self.to_dict())

    @classmethod
    def read(cls, run_dir: str | Path) -> RunConfig:
        """Read ``run_dir/config.json``.

        Raises:
            CheckpointError: no such folder or file, unreadable, corrupt, or not a run of
                this hypermpc version — with the file's name and what to do.
        """
        run_dir = Path(run_dir)
        path = run_dir / CONFIG_FILE
        if not run_dir.is_dir():
            raise CheckpointError(f"{run_dir}: no such run directory (create one with "
                                  "`hypermpc train`)")
        if not path.exists():
            raise CheckpointError(f"{path} not found: {run_dir} is not a hypermpc run "
                                  "directory (create one with `hypermpc train`)")
        return cls.from_dict(read_json(path, CheckpointError), str(path))

    @classmethod
    def for_model(cls, model: DynamicsModel, **kwargs) -> RunConfig:
        """A config whose model fields describe ``model`` (and its reference, if any)."""
        from hypermpc.models import model_reference

        return cls(model=model.name, model_signature=model_signature(model),
                   model_source=model_reference(model), **kwargs)


def _get(data: dict, key: str) -> Any:
    for part in key.split("."):
        data = data.get(part) if isinstance(data, dict) else None
    return data


def _diff(key: str, a: Any, b: Any) -> list[str]:
    """``key.sub: a → b`` for every differing leaf of two JSON-like values."""
    if a == b:
        return []
    if isinstance(a, dict) and isinstance(b, dict):
        return [line for k in dict.fromkeys([*a, *b])
                for line in _diff(f"{key}.{k}", a.get(k), b.get(k))]
    return [f"{key}: {_short(a)} → {_short(b)}"]


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 1] + "…"
