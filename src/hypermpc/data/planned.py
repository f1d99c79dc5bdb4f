"""The planned controls of closed-loop logs, stored beside a dataset (``planned.npz``).

:func:`hypermpc.data.save_dataset` writes them when its episodes carry plans
(:attr:`hypermpc.data.Episode.planned`) and :func:`hypermpc.data.load_dataset` attaches them
again: one float32 array ``[T, H, nu]`` per episode that has plans, with those episodes'
ids, the ids of the episodes without plans (a dataset that mixes closed-loop logs with other
data, e.g. ``hypermpc improve``'s) and the control names, so the plans follow the loaded
schema's control order.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from hypermpc._io import atomic_write
from hypermpc.data.schema import DataError, DatasetSchema

__all__ = ["save", "attach"]


def save(path: Path, episodes, schema: DatasetSchema) -> None:
    """Write the plans of the episodes that have them to ``path`` (the controls in
    ``schema``'s order); when none has, remove a ``path`` left by the data this save
    replaces."""
    planned = [ep for ep in episodes if ep.planned is not None]
    if not planned:
        if path.exists():
            path.unlink()
        return
    plans = {f"planned_{k}": ep.planned for k, ep in enumerate(planned)}
    without = [ep.id for ep in episodes if ep.planned is None]

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, ids=np.array([ep.id for ep in planned]),
                     without=np.array(without, dtype=str),
                     controls=np.array(list(schema.controls)), **plans)

    atomic_write(path, write)


def attach(path: Path, episodes: list, schema: DatasetSchema) -> list:
    """The episodes with their planned controls from ``path`` (written by save_dataset)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            ids = [str(i) for i in data["ids"]]
            controls = [str(c) for c in data["controls"]]
            arrays = {i: data[f"planned_{k}"] for k, i in enumerate(ids)}
            without = {str(i) for i in data["without"]} if "without" in data else set()
    except (OSError, KeyError, ValueError) as e:
        raise DataError(f"planned controls '{path}': unreadable ({e}); it is written by "
                        "save_dataset with the episodes, write both again") from None
    if sorted(controls) != sorted(schema.controls):
        raise DataError(f"planned controls '{path}': for the controls {controls}, the schema "
                        f"has {list(schema.controls)}")
    order = [controls.index(c) for c in schema.controls]
    out = []
    for ep in episodes:
        if ep.id in without:
            out.append(ep)
            continue
        if ep.id not in arrays:
            raise DataError(f"planned controls '{path}': no plans of episode {ep.id!r}; it "
                            "is written by save_dataset with the episodes, write both again")
        out.append(dataclasses.replace(ep, planned=arrays[ep.id][:, :, order]))
    return out
