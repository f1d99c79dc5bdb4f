"""The planned controls of closed-loop logs, stored beside a dataset (``planned.npz``).

:func:`hypermpc.data.save_dataset` writes them when its episodes carry plans
(:attr:`hypermpc.data.Episode.planned`) and :func:`hypermpc.data.load_dataset` attaches them
again: one float32 array ``[T, H, nu]`` per episode, with the episode ids and the control
names, so the plans follow the loaded schema's control order.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from hypermpc._io import atomic_write
from hypermpc.data.schema import DataError, DatasetSchema

__all__ = ["check_all_or_none", "save", "attach"]


def check_all_or_none(episodes) -> None:
    """Raise :class:`DataError` unless every episode or none has plans."""
    with_plans = [ep.planned is not None for ep in episodes]
    if any(with_plans) and not all(with_plans):
        missing = next(ep.id for ep in episodes if ep.planned is None)
        raise DataError(f"save_dataset: episode {missing!r} has no planned controls but "
                        "others have; save closed-loop logs and other data apart")


def save(path: Path, episodes, schema: DatasetSchema) -> None:
    """Write every episode's plans to ``path`` (the controls in ``schema``'s order); without
    plans, remove a ``path`` left by the data this save replaces."""
    if episodes[0].planned is None:
        if path.exists():
            path.unlink()
        return
    plans = {f"planned_{k}": ep.planned for k, ep in enumerate(episodes)}

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, ids=np.array([ep.id for ep in episodes]),
                     controls=np.array(list(schema.controls)), **plans)

    atomic_write(path, write)


def attach(path: Path, episodes: list, schema: DatasetSchema) -> list:
    """The episodes with their planned controls from ``path`` (written by save_dataset)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            ids = [str(i) for i in data["ids"]]
            controls = [str(c) for c in data["controls"]]
            arrays = {i: data[f"planned_{k}"] for k, i in enumerate(ids)}
    except (OSError, KeyError, ValueError) as e:
        raise DataError(f"planned controls '{path}': unreadable ({e}); it is written by "
                        "save_dataset with the episodes, write both again") from None
    if sorted(controls) != sorted(schema.controls):
        raise DataError(f"planned controls '{path}': for the controls {controls}, the schema "
                        f"has {list(schema.controls)}")
    order = [controls.index(c) for c in schema.controls]
    out = []
    for ep in episodes:
        if ep.id not in arrays:
            raise DataError(f"planned controls '{path}': no plans of episode {ep.id!r}; it "
                            "is written by save_dataset with the episodes, write both again")
        out.append(dataclasses.replace(ep, planned=arrays[ep.id][:, :, order]))
    return out
