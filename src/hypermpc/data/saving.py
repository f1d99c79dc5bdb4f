"""Save episodes as a dataset: ``episodes.parquet`` and ``schema.json`` (and, for closed-loop
logs, ``planned.npz``), each written atomically; :func:`hypermpc.data.load_dataset` reads
them back bit for bit."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

import hypermpc.data.planned as planned_io
from hypermpc.data._checks import Locator, check_finite, check_time
from hypermpc.data.loading import PLANNED_FILE, SAVED_FILE, Dataset, Episode
from hypermpc.data.schema import DataError, DatasetSchema, _replace, atomic_write

__all__ = ["save_dataset"]


def save_dataset(folder: str | os.PathLike[str], dataset_or_episodes: Dataset | Sequence[Episode],
                 schema: DatasetSchema | None = None) -> Path:
    """Write episodes as ``episodes.parquet`` plus ``schema.json``, both atomically.

    The written schema is ``schema`` with ``files = ["episodes.parquet"]``,
    ``episode_column = "episode"`` and ``time_column = "t"``; the other columns keep the
    schema's column names. ``load_dataset(folder, model)`` returns the same ids, times,
    states, controls and extras (bit-exact float64).

    Args:
        folder: target folder (created if needed).
        dataset_or_episodes: a :class:`Dataset` or a sequence of :class:`Episode` whose array
            columns follow the order of ``schema.states``/``schema.controls``.
        schema: the schema; defaults to the dataset's own (required for a bare sequence).

    Returns:
        The folder path.

    Raises:
        DataError: if there is nothing to save, no schema, the episodes do not match the
            schema or hold NaN/inf or non-uniform time, a column would be ambiguous, or the
            folder already holds a ``schema.toml``.
    """
    folder = Path(folder)
    if isinstance(dataset_or_episodes, Dataset):
        episodes = dataset_or_episodes.episodes
        schema = schema if schema is not None else dataset_or_episodes.schema
    else:
        episodes = tuple(dataset_or_episodes)
        if schema is None:
            raise DataError("save_dataset: pass the schema when saving a sequence of episodes")
    if not episodes:
        raise DataError("save_dataset: no episodes to save")
    units = dict(schema.units)
    if schema.time_column is not None and schema.time_column in units:
        units["t"] = units.pop(schema.time_column)
    out_schema = _replace(schema, files=(SAVED_FILE,), episode_column="episode",
                          time_column="t", units=units)
    Dataset(out_schema, episodes)  # shape and id checks

    for ep in episodes:
        loc = Locator(ep.source or "<memory>", False, None, label="episode " + repr(ep.id)
                       + " from")
        chans = np.concatenate([ep.t[:, None], ep.states, ep.controls,
                                *[v[:, None] for v in ep.extras.values()]], axis=1)
        names = ["t", *schema.states, *schema.controls, *ep.extras]
        check_finite(chans, names, loc)
        check_time(ep.t, schema.sample_time, schema.time_tolerance, "t", loc)

    columns: dict[str, np.ndarray] = {
        "episode": np.repeat(np.array([ep.id for ep in episodes], dtype=object),
                             [len(ep) for ep in episodes]),
        "t": np.concatenate([ep.t for ep in episodes]),
    }
    channel_data = [(col, np.concatenate([ep.states[:, k] for ep in episodes]))
                    for k, col in enumerate(schema.states.values())]
    channel_data += [(col, np.concatenate([ep.controls[:, k] for ep in episodes]))
                     for k, col in enumerate(schema.controls.values())]
    channel_data += [(col, np.concatenate([ep.extras[name] for ep in episodes]))
                     for name, col in schema.extras.items()]
    for col, data in channel_data:
        if col in columns and not np.array_equal(columns[col], data):
            raise DataError(
                f"save_dataset: column {col!r} would hold two different channels; give each "
                "channel its own column in the schema"
            )
        columns[col] = data

    folder.mkdir(parents=True, exist_ok=True)
    if (folder / "schema.toml").exists():
        raise DataError(
            f"save_dataset: folder '{folder}' already holds schema.toml; save to another folder "
            "or remove it"
        )
    frame = pd.DataFrame(columns)
    atomic_write(folder / SAVED_FILE, lambda tmp: frame.to_parquet(tmp, index=False))
    planned_io.save(folder / PLANNED_FILE, episodes, schema)
    out_schema.save(folder / "schema.json")
    return folder
