"""Fingerprints of datasets: which data a run was trained on, checked when it is evaluated."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence

import numpy as np

from hypermpc.data.loading import Dataset

__all__ = ["fingerprint", "episodes_digest"]


def episodes_digest(dataset: Dataset, ids: Sequence[str]) -> str:
    """SHA-256 of the ids, times, states and controls of these episodes, in this order."""
    digest = hashlib.sha256()
    for episode in dataset.subset(list(ids)):
        digest.update(episode.id.encode() + b"\0")
        for array in (episode.t, episode.states, episode.controls):
            digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return digest.hexdigest()


def fingerprint(dataset: Dataset, split: Mapping[str, Sequence[str]]) -> dict:
    """What identifies the data of a run: schema, sizes and a content hash per split.

    Returns:
        ``{"schema": sha256 of the schema's channels and sample time, "n_episodes",
        "n_samples", "splits": {split: sha256 of its episodes}}``.
    """
    schema = dataset.schema
    channels = {"sample_time": schema.sample_time, "states": list(schema.states),
                "controls": list(schema.controls)}
    return {
        "schema": hashlib.sha256(json.dumps(channels, sort_keys=True).encode()).hexdigest(),
        "n_episodes": len(dataset),
        "n_samples": int(sum(len(e) for e in dataset)),
        "splits": {name: episodes_digest(dataset, ids) for name, ids in split.items()},
    }
