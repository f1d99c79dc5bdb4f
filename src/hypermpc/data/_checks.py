"""Checks of the values read from a data file; failures name the file, column and row."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from hypermpc.data.schema import DataError, DataWarning

SPIKE_RATIO = 1e6
"""A value more than this many times its column's typical magnitude is implausible.

Six orders of magnitude separate a logging or unit error (a sentinel such as 1e12, a value in
the wrong unit) from the spread of a physical signal; training on such a value does not fail,
it just fits the outlier.
"""


MAGNITUDE_LIMIT = 1e9
"""A channel whose typical magnitude exceeds this is implausible in any unit a log would use.

No state, control or extra of a robot in SI units comes near it (a position on Earth in
metres is below 1e8); a whole column this large is a unit or scaling error, which the
relative check (:data:`SPIKE_RATIO`, against the column's own scale) cannot see.
"""


class Locator:
    """Formats 'file ..., row ...' locations for error messages."""

    def __init__(self, path: Path | str, is_csv: bool, episode_ids: np.ndarray | None,
                 episode_starts: dict[str, int] | None = None, label: str = "file") -> None:
        self.path = path
        self.is_csv = is_csv
        self.episode_ids = episode_ids
        self.episode_starts = episode_starts or {}
        self.label = label

    def __call__(self, row: int, column: str | None = None) -> str:
        s = f"{self.label} '{self.path}'"
        if column is not None:
            s += f", column {column!r}"
        s += f", row {row}"
        if self.is_csv:
            s += f" (0-based data row; line {row + 2} of the CSV)"
        if self.episode_ids is not None:
            ep = str(self.episode_ids[row])
            start = self.episode_starts.get(ep)
            s += f", episode {ep!r}"
            if start is not None:
                s += f" row {row - start}"
        return s


def to_float(df: pd.DataFrame, col: str, loc: Locator) -> np.ndarray:
    s = df[col]
    if pd.api.types.is_bool_dtype(s) or pd.api.types.is_numeric_dtype(s):
        return s.to_numpy(dtype=np.float64, na_value=np.nan)
    coerced = pd.to_numeric(s, errors="coerce")
    bad = np.flatnonzero(coerced.isna().to_numpy() & s.notna().to_numpy())
    if bad.size:
        r = int(bad[0])
        raise DataError(
            f"{loc(r, col)}: value {s.iloc[r]!r} is not a number; fix or remove that row"
        )
    return coerced.to_numpy(dtype=np.float64, na_value=np.nan)


def check_finite(values: np.ndarray, columns: Sequence[str], loc: Callable[[int, str], str]
                  ) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        r = int(np.argmax(bad.any(axis=1)))
        c = int(np.argmax(bad[r]))
        raise DataError(
            f"{loc(r, columns[c])}: value is {values[r, c]} (NaN and ±inf are not allowed). "
            "Fill or drop the missing samples, or split the episode at the gap."
        )


def check_time(t: np.ndarray, sample_time: float, tol: float, column: str,
                loc: Callable[[int, str], str]) -> None:
    """Strictly increasing, uniform steps; ``loc(k, column)`` locates sample k of ``t``."""
    if t.shape[0] < 2:
        return
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        r = int(bad[0]) + 1
        raise DataError(
            f"{loc(r, column)}: time does not increase (t = {float(t[r])!r} s after "
            f"t = {float(t[r - 1])!r} s in the previous row). Sort the rows by time, remove "
            "duplicated rows, or give separate runs separate episode ids."
        )
    scale = np.maximum(np.abs(t[1:]), np.abs(t[:-1]))
    allowed = tol * sample_time + 4 * np.finfo(np.float64).eps * scale
    bad = np.flatnonzero(np.abs(dt - sample_time) > allowed)
    if bad.size:
        r = int(bad[0]) + 1
        raise DataError(
            f"{loc(r, column)}: time step {dt[r - 1]:.9g} s (from the previous row) differs "
            f"from the expected sample_time {sample_time:.9g} s (relative tolerance "
            f"{tol:g}). Resample the log to a uniform grid, split the episode at gaps, or "
            "fix 'sample_time'/'time_tolerance' in the schema."
        )


def episode_ids(df: pd.DataFrame, col: str, loc: Locator) -> np.ndarray:
    s = df[col]
    na = np.flatnonzero(s.isna().to_numpy())
    if na.size:
        raise DataError(
            f"{loc(int(na[0]), col)}: the episode id is missing; give every row an episode id"
        )
    if pd.api.types.is_bool_dtype(s):
        ids = s.astype(str).to_numpy()
    elif pd.api.types.is_integer_dtype(s):
        ids = s.to_numpy(dtype=np.int64).astype(str)
    elif pd.api.types.is_float_dtype(s):
        v = s.to_numpy(dtype=np.float64)
        inf = np.flatnonzero(~np.isfinite(v))
        if inf.size:
            raise DataError(f"{loc(int(inf[0]), col)}: the episode id is {v[inf[0]]}")
        ids = v.astype(np.int64).astype(str) if np.all(v == np.round(v)) else v.astype(str)
    else:
        ids = s.astype(str).to_numpy()
    return np.asarray(ids, dtype=object)


def check_scale(values: np.ndarray, columns: Sequence[str], loc: Callable[[int, str], str],
                strict: bool) -> None:
    """Warn (raise if ``strict``) where a column holds a value over ``SPIKE_RATIO`` × its scale,
    or where the column's scale itself is over :data:`MAGNITUDE_LIMIT`.

    The scale of a column is the 99th percentile of ``|value|`` over the file (the ``lower``
    order statistic, so one spike cannot raise it, however short the file; a bad value in more
    than 1 % of the rows is the scale and goes unnoticed), or for a mostly zero column (contact
    flags, idle controls) the median ``|value|`` of its nonzero rows.

    Args:
        values: ``[rows, len(columns)]`` finite channel values of one file.
        columns: the column names.
        loc: ``loc(row, column)`` locates a value for the message.
        strict: raise :class:`DataError` instead of warning with :class:`DataWarning`.
    """
    magnitude = np.abs(values)
    scales = np.quantile(magnitude, 0.99, axis=0, method="lower")
    for c, column in enumerate(columns):
        if scales[c] > MAGNITUDE_LIMIT:
            r = int(np.argmax(magnitude[:, c] >= scales[c]))
            message = (
                f"{loc(r, column)}: the column's typical magnitude {scales[c]:.3g} (the 99th "
                f"percentile of |value| in this file) is beyond {MAGNITUDE_LIMIT:g}, which no "
                "physical quantity of a log reaches: the column is in the wrong unit or "
                "scaled; fix the log or the schema's column")
            if strict:
                raise DataError(message + ".")
            warnings.warn(message + ", or pass strict=True to load_dataset to reject such "
                          "files.", DataWarning, stacklevel=4)
            continue
        scale, basis = scales[c], "the 99th percentile of |value| in this file"
        if scale == 0:
            nonzero = magnitude[:, c][magnitude[:, c] > 0]
            if nonzero.size == 0:
                continue
            scale = np.quantile(nonzero, 0.5, method="lower")
            basis = "the median |value| of its nonzero rows in this file; it is mostly zero"
        bad = np.flatnonzero(magnitude[:, c] > SPIKE_RATIO * scale)
        if not bad.size:
            continue
        r = int(bad[0])
        others = f"; {bad.size - 1} later row(s) of this column as well" if bad.size > 1 else ""
        message = (
            f"{loc(r, column)}: value {float(values[r, c])!r} is more than {SPIKE_RATIO:g} times "
            f"the column's typical magnitude {scale:.3g} ({basis}){others}. This is almost "
            "certainly a logging or unit error: clean the log (fix or drop the row, or split "
            "the episode there)"
        )
        if strict:
            raise DataError(message + ".")
        # stacklevel 4: the caller of load_dataset (via _episodes_from_file)
        warnings.warn(message + ", or pass strict=True to load_dataset to reject such files.",
                      DataWarning, stacklevel=4)
