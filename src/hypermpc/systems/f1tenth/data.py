"""The real F1TENTH driving logs: schema, loader, fixed split (data README).

The logs (``../shared/data/f1tenth/lab_rss1_test.csv`` next to the repository) are *not*
part of the package: every function takes the CSV's path, and :func:`find_default_csv` only
looks for the file where this project's checkout expects it.

The CSV's first column has an empty header (it was a pandas index holding the time stamps
[s]); pandas reads it as ``"Unnamed: 0"``. :func:`f1tenth_schema` takes whatever name
pandas gives the first column as the schema's ``time_column``, so the loader checks that the
time is uniform (0.01 s) inside every run. The time jumps between runs are fine because the
loader checks time per episode (``run_id``).
"""

from __future__ import annotations

import glob
import os
import tempfile
from pathlib import Path

import pandas as pd

from hypermpc.data import DataError, Dataset, DatasetSchema, load_dataset
from hypermpc.models.car import SINGLE_TRACK

__all__ = [
    "F1TENTH_SPLIT",
    "F1TENTH_RUN_IDS",
    "F1TENTH_HISTORY",
    "F1TENTH_HORIZON",
    "F1TENTH_STRIDE",
    "SAMPLE_TIME",
    "DEFAULT_CSV_RELATIVE",
    "f1tenth_schema",
    "load_f1tenth",
    "find_default_csv",
]

SAMPLE_TIME = 0.01
"""Sample period of the logs [s] (100 Hz, data README)."""
F1TENTH_HISTORY = 50
"""History length of the paper's car windows [samples] (the paper's appendix D.3)."""
F1TENTH_HORIZON = 85
"""Prediction horizon of the paper's car windows [samples] (the paper's appendix D.3)."""
F1TENTH_STRIDE = 5
"""Window stride of the paper's car experiment [samples] (the paper's appendix D.3)."""

F1TENTH_SPLIT: dict[str, list[str]] = {
    "train": ["2", "21", "37", "60", "77", "85", "96", "111", "132", "141"],
    "val": ["29", "134"],
    "test": ["45", "104", "167"],
}
"""The project's fixed split of the 15 runs by ``run_id`` (data README), so that results are
comparable across versions; the paper's own train/val files are not public."""

F1TENTH_RUN_IDS: tuple[str, ...] = ("2", "21", "29", "37", "45", "60", "77", "85", "96",
                                    "104", "111", "132", "134", "141", "167")
"""The 15 run ids of ``lab_rss1_test.csv``, in file order."""

DEFAULT_CSV_RELATIVE = Path("..") / "shared" / "data" / "f1tenth" / "lab_rss1_test.csv"
"""Where the logs lie relative to the project's root (the checkout's ``../shared/data``)."""

_STATES = {"v_x": "v_x", "v_y": "v_y", "r": "r"}
_CONTROLS = {"omega": "omega_wheels", "delta": "delta"}
_EXTRAS = {"x": "x", "y": "y", "yaw": "yaw", "Iq": "Iq", "friction": "friction"}
_UNITS = {"v_x": "m/s", "v_y": "m/s", "r": "rad/s", "omega": "m/s", "delta": "rad",
          "x": "m", "y": "m", "yaw": "rad", "Iq": "A", "friction": "-"}
_EPISODE_COLUMN = "run_id"


def f1tenth_schema(csv_path: str | os.PathLike[str]) -> DatasetSchema:
    """Dataset schema mapping the F1TENTH log's columns to the ``single_track`` model.

    Args:
        csv_path: the log CSV (e.g. ``lab_rss1_test.csv``); only its header row is read, to
            find the name pandas gives the unnamed first (time) column.

    Returns:
        The schema: time column = the first column [s], episodes by ``run_id``, states
        ``v_x, v_y, r``, controls ``omega`` (column ``omega_wheels``) and ``delta``, extras
        ``x, y, yaw, Iq, friction``, sample time 0.01 s, units, and ``files`` = the CSV's
        absolute path (glob-escaped: the loader reads ``files`` as patterns, so a path
        with ``*?[`` must not be expanded).

    Raises:
        DataError: if the file cannot be read, or its first column is one of the named data
            columns (so that there is no time column).
    """
    path = Path(csv_path).resolve()
    try:
        columns = [str(c) for c in pd.read_csv(path, nrows=0).columns]
    except Exception as e:  # pandas raises many exception types for unreadable files
        raise DataError(f"cannot read the header of the F1TENTH log '{path}': "
                        f"{type(e).__name__}: {e}") from None
    named = {_EPISODE_COLUMN, *_STATES.values(), *_CONTROLS.values(), *_EXTRAS.values()}
    if not columns or columns[0] in named:
        raise DataError(
            f"file '{path}': the first column must hold the time stamps [s] (in the original "
            f"log it has an empty header), but the columns are {columns}. Pass the original "
            "lab_rss1_test.csv or a copy that keeps its first column."
        )
    time_column = columns[0]
    return DatasetSchema(
        model=SINGLE_TRACK.name,
        sample_time=SAMPLE_TIME,
        states=dict(_STATES),
        controls=dict(_CONTROLS),
        extras=dict(_EXTRAS),
        time_column=time_column,
        episode_column=_EPISODE_COLUMN,
        files=(glob.escape(str(path)),),
        units={**_UNITS, time_column: "s"},
    )


def load_f1tenth(csv_path: str | os.PathLike[str],
                 min_length: int = F1TENTH_HISTORY + F1TENTH_HORIZON) -> Dataset:
    """Load and check the F1TENTH log for the ``single_track`` model.

    The schema of :func:`f1tenth_schema` is written to a temporary folder and read by
    :func:`hypermpc.data.load_dataset`, so the real file goes through every check of the
    generic loader (missing columns, NaN/inf, uniform time inside each run, contiguous runs).

    Args:
        csv_path: the log CSV.
        min_length: minimum samples per run [samples]; default history + horizon = 135.

    Returns:
        The dataset: one episode per run (id = ``run_id`` as a string, file order), states
        ``[T, 3]`` = ``[v_x, v_y, r]``, controls ``[T, 2]`` = ``[omega, delta]``, extras
        ``x, y, yaw, Iq, friction``; the episodes' ``source`` is the CSV's absolute path.

    Raises:
        DataError: for any problem of the file, naming the file, column and row.
    """
    schema = f1tenth_schema(csv_path)
    with tempfile.TemporaryDirectory(prefix="hypermpc_f1tenth_") as tmp:
        schema_file = schema.save(Path(tmp) / "schema.json")
        return load_dataset(schema_file, SINGLE_TRACK, min_length=min_length)


def find_default_csv() -> Path | None:
    """Find ``../shared/data/f1tenth/lab_rss1_test.csv`` next to the project, if present.

    Looks relative to the current working directory, then relative to every folder above
    this file (one of which is the repository root of a source checkout).

    Returns:
        The resolved path of the first existing candidate, or ``None`` (e.g. for an
        installed package without the data).
    """
    roots = [Path.cwd(), *Path(__file__).resolve().parents]
    for root in roots:
        candidate = root / DEFAULT_CSV_RELATIVE
        if candidate.is_file():
            return candidate.resolve()
    return None
