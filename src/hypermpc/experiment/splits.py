"""A system's data and its split by episode: the system's loader or the dataset format, a
fixed split, a split file, or 70/20/10 by episode; windows of a split."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from hypermpc.data import (
    DataError,
    Dataset,
    Windows,
    concat_windows,
    load_dataset,
    make_windows,
    split_episodes,
)
from hypermpc.data.windows import FutureControls, split_counts
from hypermpc.experiment.system import Preset, System

__all__ = ["load_system_data", "read_split_file", "split_windows", "load_dataset_of"]


def read_split_file(path: str | Path, dataset: Dataset, *, need_training: bool = True
                    ) -> dict[str, list[str]]:
    """A split given as a file: JSON ``{"train": [ids], "val": [ids], "test": [ids]}`` (a
    published train/validation/test list), checked against the dataset.

    Args:
        path: the JSON file.
        dataset: the data its ids must name.
        need_training: the training and validation lists must not be empty (training);
            False for evaluation, which reads the test list only.

    Raises:
        DataError: the file cannot be read, is not such an object, names an episode the
            data do not hold, puts an episode in two splits, or lacks a split it needs.
    """
    import json

    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(f"--split {path}: cannot read it as JSON ({exc}); give a file "
                        '{"train": [...], "val": [...], "test": [...]} of episode ids') from None
    if not isinstance(raw, dict) or not set(raw) <= {"train", "val", "test"} or not all(
            isinstance(v, list) for v in raw.values()):
        raise DataError(f"--split {path}: expected an object with the lists \"train\", "
                        "\"val\" and \"test\" of episode ids, got "
                        f"{type(raw).__name__} {list(raw) if isinstance(raw, dict) else ''}")
    split = {k: [str(i) for i in raw.get(k, [])] for k in ("train", "val", "test")}
    known = set(dataset.ids)
    for name, ids in split.items():
        missing = [i for i in ids if i not in known]
        if missing:
            raise DataError(f"--split {path}: the {name} episodes {missing[:5]} are not in the "
                            f"data (its episodes: {list(dataset.ids)[:5]}...)")
        if len(set(ids)) != len(ids):
            raise DataError(f"--split {path}: the {name} list repeats an episode")
    for a, b in (("train", "val"), ("train", "test"), ("val", "test")):
        both = sorted(set(split[a]) & set(split[b]))
        if both:
            raise DataError(f"--split {path}: episodes {both[:5]} are in both {a} and {b}")
    needed = ("train", "val") if need_training else ("test",)
    empty = [k for k in needed if not split[k]]
    if empty:
        raise DataError(f"--split {path}: the {' and '.join(empty)} list is empty")
    return split


def load_system_data(system: System, data_path: str | Path, preset: Preset,
                     min_length: int | None = None, split_file: str | Path | None = None
                     ) -> tuple[Dataset, dict[str, list[str]]]:
    """Load a dataset for ``system`` and split it by episode.

    ``split_file`` (:func:`read_split_file`) when given; else the system's fixed split when
    it has one; otherwise 70/20/10 by episode with the preset's ``split_seed``.

    Raises:
        DataError: if the data cannot be loaded, lack episodes of the split, or are too few
            to split.
    """
    min_length = preset.history + preset.horizon if min_length is None else min_length
    dataset = load_dataset_of(system, data_path, min_length)
    if split_file is not None:
        return dataset, read_split_file(split_file, dataset)
    fixed = system.data.fixed_split
    if fixed is not None:
        missing = sorted({i for ids in fixed.values() for i in ids} - set(dataset.ids))
        if missing:
            raise DataError(f"{data_path}: the fixed {system.name} split needs episodes "
                            f"{missing}, which are not in the data")
        return dataset, {k: list(v) for k, v in fixed.items()}
    try:
        train, val, test = split_episodes(dataset.ids, seed=preset.split_seed)
    except DataError:
        train = []
    if not (train and val and test):
        raise DataError(
            f"{data_path}: {len(dataset)} episode(s) are too few to split by episode into "
            f"training, validation and test episodes (70 / 20 / 10 %: at least "
            f"{_fewest_episodes()} episodes); bring more episodes, or give the split as a "
            "file (--split)") from None
    return dataset, {"train": train, "val": val, "test": test}


def _fewest_episodes(fractions=(0.7, 0.2, 0.1)) -> int:
    """The fewest episodes the default split gives a non-empty split each."""
    return next(n for n in range(3, 1000)
                if all(split_counts(n, fractions)))


def load_dataset_of(system: System, data_path: str | Path, min_length: int) -> Dataset:
    """The dataset at ``data_path`` through the system's loader or the dataset format."""
    if system.data.load is not None:
        return system.data.load(data_path, min_length)
    return load_dataset(data_path, system.model, min_length=min_length)


def split_windows(dataset: Dataset, ids, preset: Preset, split: str,
                  extras: bool = True, future: FutureControls = FutureControls.APPLIED
                  ) -> Windows:
    """The windows of a split's episodes; ``extras=False`` leaves the hidden signals out
    (training never reads them, and on the drone they are as large as the states).

    ``future``: the controls their horizon holds. ``PLANNED`` takes the plans of the
    episodes that have them (closed-loop logs) and the applied controls of the others: in
    open-loop data what was planned is what was applied.
    """
    episodes = dataset.subset(list(ids)).episodes
    if not extras:
        episodes = [replace(e, extras={}) for e in episodes]

    def windows(part, kind):
        return make_windows(part, preset.history, preset.horizon, preset.stride(split),
                            future=kind)

    if FutureControls(future) is FutureControls.APPLIED:
        return windows(episodes, FutureControls.APPLIED)
    logged = [e for e in episodes if e.planned is not None]
    if not logged:
        raise DataError("planned future controls: none of the training episodes is a "
                        "closed-loop log with plans; train on the applied controls")
    other = [e for e in episodes if e.planned is None]
    return concat_windows([windows(logged, FutureControls.PLANNED)]
                          + ([windows(other, FutureControls.APPLIED)] if other else []))
