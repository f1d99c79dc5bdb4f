"""Checkpoints: weights + config + normalisation + data schema, written atomically.

A run directory holds ``best.eqx`` (the weights selected on validation), ``config.json``
(everything needed to rebuild the predictor skeleton: model, predictor spec, normaliser
scales, horizon, the initial θ, the data schema), ``history.json`` (per-epoch losses) and
``resume.eqx`` (optimiser state and counters for ``--resume``).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from hypermpc._io import atomic_write_bytes, atomic_write_json
from hypermpc.models import get_model
from hypermpc.predictors import HistoryNormaliser, Predictor, PredictorSpec, build_predictor

__all__ = ["CheckpointError", "save_weights", "load_weights", "write_config", "read_config",
           "skeleton_from_config", "load_run"]

CONFIG_FILE = "config.json"
BEST_FILE = "best.eqx"
RESUME_FILE = "resume.eqx"
HISTORY_FILE = "history.json"
FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    """A run directory is missing files or does not match this version of hypermpc."""


def save_weights(path: str | Path, tree: Any) -> Path:
    """Serialise the arrays of a pytree (predictor, optimiser state, ...) atomically."""
    buffer = io.BytesIO()
    eqx.tree_serialise_leaves(buffer, tree)
    return atomic_write_bytes(path, buffer.getvalue())


def load_weights(path: str | Path, like: Any) -> Any:
    """Load arrays saved by :func:`save_weights` into a pytree of the same structure."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path} does not exist; train first or check the run directory")
    try:
        with open(path, "rb") as fh:
            return eqx.tree_deserialise_leaves(fh, like)
    except Exception as exc:  # noqa: BLE001 - re-raised with the file name and a fix
        raise CheckpointError(
            f"{path} does not match the predictor described by {path.parent / CONFIG_FILE} "
            f"({exc}); retrain, or use the hypermpc version that wrote it"
        ) from exc


def write_config(run_dir: str | Path, config: dict) -> Path:
    config = {"format_version": FORMAT_VERSION, **config}
    return atomic_write_json(Path(run_dir) / CONFIG_FILE, config)


def read_config(run_dir: str | Path) -> dict:
    path = Path(run_dir) / CONFIG_FILE
    if not path.exists():
        raise CheckpointError(
            f"{path} not found: {run_dir} is not a hypermpc run directory "
            "(create one with `hypermpc train`)"
        )
    config = json.loads(path.read_text())
    if config.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: unsupported format_version {config.get('format_version')}")
    return config


def skeleton_from_config(config: dict) -> Predictor:
    """Rebuild a predictor with the stored structure (weights are loaded separately)."""
    model = get_model(config["model"])
    norm = config["normaliser"]
    normaliser = HistoryNormaliser(norm["angle_mask"], norm["state_scale"],
                                   norm["control_scale"])
    spec = PredictorSpec.from_dict(config["predictor"])
    return build_predictor(spec, model, normaliser, horizon=config["horizon"],
                           theta_init=np.asarray(config["theta_init"]),
                           key=jax.random.PRNGKey(0))


def load_run(run_dir: str | Path) -> tuple[Predictor, dict]:
    """Load the validation-selected predictor of a run and its config."""
    config = read_config(run_dir)
    predictor = load_weights(Path(run_dir) / BEST_FILE, skeleton_from_config(config))
    return predictor, config


def normaliser_to_dict(normaliser: HistoryNormaliser) -> dict:
    return {"angle_mask": list(normaliser.angle_mask),
            "state_scale": np.asarray(normaliser.state_scale.value).tolist(),
            "control_scale": np.asarray(normaliser.control_scale.value).tolist()}
