"""Load and save datasets of logged episodes (CSV or Parquet plus a schema file).

Two layouts are supported (SPEC §8):

* one file per episode (``episode_column`` absent): the episode id is the file's path
  relative to the schema's folder, without its extension (``episode_3.csv`` -> ``"episode_3"``);
* one or more files holding several episodes, with an episode-id column
  (``episode_column``): each episode's rows must be contiguous and in time order; episode ids
  must be unique across files.

Every check failure raises :class:`DataError` with a message naming the file, the column and
the row (0-based data row in that file; for CSV also the line number; with an episode column
also the episode id), and what to do about it.
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from hypermpc.data.schema import (
    DataError,
    DatasetSchema,
    _replace,
    atomic_write,
    find_schema_file,
)

if TYPE_CHECKING:
    from hypermpc.models import DynamicsModel

__all__ = ["DataError", "Episode", "Dataset", "load_dataset", "save_dataset"]

_CSV_SUFFIXES = (".csv", ".csv.gz")
_PARQUET_SUFFIXES = (".parquet", ".pq")
_DEFAULT_PATTERNS = tuple(f"*{s}" for s in _CSV_SUFFIXES + _PARQUET_SUFFIXES)
SAVED_FILE = "episodes.parquet"
"""File name written by :func:`save_dataset`."""


# --------------------------------------------------------------------------------------
# containers
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Episode:
    """One uniformly sampled run of the system.

    Row ``k`` holds the state at time ``t[k]`` and the control applied from ``t[k]`` to
    ``t[k+1]`` (zero-order hold).

    Attributes:
        id: episode identifier, unique within a dataset.
        t: sample times ``[T]`` [s], strictly increasing with a uniform step.
        states: ``[T, nx]`` states, columns in the order of the schema's ``states``
            (the model's order for loaded datasets).
        controls: ``[T, nu]`` controls, columns in the order of the schema's ``controls``.
        extras: extra channels by name, each ``[T]``.
        source: file the episode was read from (relative to the schema's folder), or ``""``.

    Raises:
        DataError: if the array shapes are inconsistent.
    """

    id: str
    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "id", str(self.id))
        t = np.asarray(self.t, dtype=np.float64)
        x = np.asarray(self.states, dtype=np.float64)
        u = np.asarray(self.controls, dtype=np.float64)
        if t.ndim != 1:
            raise DataError(f"episode {self.id!r}: t must have shape [T], got {t.shape}")
        n = t.shape[0]
        for name, arr in (("states", x), ("controls", u)):
            if arr.ndim != 2 or arr.shape[0] != n:
                raise DataError(
                    f"episode {self.id!r}: {name} must have shape [T={n}, channels], "
                    f"got {arr.shape}"
                )
        extras = {}
        for name, arr in self.extras.items():
            a = np.asarray(arr, dtype=np.float64)
            if a.shape != (n,):
                raise DataError(
                    f"episode {self.id!r}: extra {name!r} must have shape [T={n}], got {a.shape}"
                )
            extras[str(name)] = a
        set_(self, "t", t)
        set_(self, "states", x)
        set_(self, "controls", u)
        set_(self, "extras", extras)

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class Dataset:
    """A schema plus its episodes.

    Attributes:
        schema: the schema; ``states``/``controls``/``extras`` give the array column order.
        episodes: the episodes, in a stable order (file order, then order of appearance).

    Raises:
        DataError: on duplicate episode ids or arrays that do not match the schema.
    """

    schema: DatasetSchema
    episodes: tuple[Episode, ...]

    def __post_init__(self) -> None:
        eps = tuple(self.episodes)
        object.__setattr__(self, "episodes", eps)
        nx, nu = len(self.schema.states), len(self.schema.controls)
        extras = set(self.schema.extras)
        seen: dict[str, str] = {}
        for ep in eps:
            if not isinstance(ep, Episode):
                raise DataError(f"Dataset.episodes must hold Episode objects, got {type(ep)}")
            if ep.id in seen:
                raise DataError(
                    f"duplicate episode id {ep.id!r} (in '{seen[ep.id]}' and '{ep.source}'); "
                    "episode ids must be unique across all files — rename one of them"
                )
            seen[ep.id] = ep.source
            if ep.states.shape[1] != nx or ep.controls.shape[1] != nu:
                raise DataError(
                    f"episode {ep.id!r}: has {ep.states.shape[1]} states and "
                    f"{ep.controls.shape[1]} controls, the schema has {nx} "
                    f"{list(self.schema.states)} and {nu} {list(self.schema.controls)}"
                )
            if set(ep.extras) != extras:
                raise DataError(
                    f"episode {ep.id!r}: extras {sorted(ep.extras)} differ from the schema's "
                    f"{sorted(extras)}"
                )

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[Episode]:
        return iter(self.episodes)

    def __getitem__(self, index: int) -> Episode:
        return self.episodes[index]

    @property
    def ids(self) -> tuple[str, ...]:
        """Episode ids, in dataset order."""
        return tuple(ep.id for ep in self.episodes)

    @property
    def sample_time(self) -> float:
        """Sample period [s]."""
        return self.schema.sample_time

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.schema.state_names

    @property
    def control_names(self) -> tuple[str, ...]:
        return self.schema.control_names

    @property
    def extra_names(self) -> tuple[str, ...]:
        return self.schema.extra_names

    def subset(self, ids: Sequence[str]) -> Dataset:
        """The dataset restricted to some episodes.

        Args:
            ids: episode ids, in the order wanted in the result.

        Returns:
            A new dataset with the same schema.

        Raises:
            KeyError: if an id is not in the dataset.
            DataError: if an id is repeated.
        """
        by_id = {ep.id: ep for ep in self.episodes}
        missing = [i for i in ids if i not in by_id]
        if missing:
            shown = list(self.ids[:10]) + (["..."] if len(self) > 10 else [])
            raise KeyError(f"episode id(s) {missing[:10]} not in the dataset; its ids are {shown}")
        return Dataset(self.schema, tuple(by_id[i] for i in ids))


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def _natural_key(path: Path) -> list[object]:
    parts = re.split(r"(\d+)", str(path))
    return [int(p) if p.isdigit() else p for p in parts]


def _strip_suffix(name: str) -> str:
    low = name.lower()
    for s in _CSV_SUFFIXES + _PARQUET_SUFFIXES:
        if low.endswith(s):
            return name[: -len(s)]
    return name


def _relative(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def _has_magic(pattern: str) -> bool:
    return any(c in pattern for c in "*?[")


def _resolve_files(schema: DatasetSchema, schema_file: Path) -> list[Path]:
    root = schema_file.parent
    patterns = schema.files or _DEFAULT_PATTERNS
    out: list[Path] = []
    for pat in patterns:
        full = os.path.join(root, pat)
        if _has_magic(pat):
            matches = [Path(m) for m in glob.glob(full, recursive=True) if os.path.isfile(m)]
        else:
            matches = [Path(full)] if os.path.isfile(full) else []
        matches = [m for m in matches if m.resolve() != schema_file.resolve()]
        if not matches and schema.files:
            what = "pattern" if _has_magic(pat) else "file"
            raise DataError(
                f"schema file '{schema_file}': {what} {pat!r} in 'files' matched no file in "
                f"'{root}'; fix the name/pattern (it is relative to the schema's folder)"
            )
        for m in sorted(matches, key=_natural_key):
            if m not in out:
                out.append(m)
    if not out:
        raise DataError(
            f"schema file '{schema_file}': no data files matched in '{root}' (looked for "
            f"{list(patterns)}); put the CSV/Parquet files next to the schema or list them in "
            "the schema's 'files'"
        )
    return out


def _read_table(path: Path) -> tuple[pd.DataFrame, bool]:
    name = path.name.lower()
    if name.endswith(_CSV_SUFFIXES):
        kind, is_csv = "CSV", True
    elif name.endswith(_PARQUET_SUFFIXES):
        kind, is_csv = "Parquet", False
    else:
        raise DataError(
            f"file '{path}': unsupported file type; supported extensions are "
            f"{list(_CSV_SUFFIXES + _PARQUET_SUFFIXES)} — convert the file or remove it from "
            "the schema's 'files'"
        )
    try:
        df = pd.read_csv(path, low_memory=False) if is_csv else pd.read_parquet(path)
    except Exception as e:  # pandas/pyarrow raise many exception types for bad files
        raise DataError(
            f"cannot read file '{path}' as {kind}: {type(e).__name__}: {e}. Check that it is a "
            f"valid {kind} file" + (" with a header row" if is_csv else "") + "."
        ) from None
    df.columns = [str(c) for c in df.columns]
    return df.reset_index(drop=True), is_csv


class _Locator:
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


def _to_float(df: pd.DataFrame, col: str, loc: _Locator) -> np.ndarray:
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


def _check_finite(values: np.ndarray, columns: Sequence[str], loc: Callable[[int, str], str]
                  ) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        r = int(np.argmax(bad.any(axis=1)))
        c = int(np.argmax(bad[r]))
        raise DataError(
            f"{loc(r, columns[c])}: value is {values[r, c]} (NaN and ±inf are not allowed). "
            "Fill or drop the missing samples, or split the episode at the gap."
        )


def _check_time(t: np.ndarray, sample_time: float, tol: float, column: str,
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


def _episode_ids(df: pd.DataFrame, col: str, loc: _Locator) -> np.ndarray:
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


def _column_roles(schema: DatasetSchema) -> dict[str, list[str]]:
    roles: dict[str, list[str]] = {}
    for kind, label in (("states", "state"), ("controls", "control"), ("extras", "extra")):
        for name, col in getattr(schema, kind).items():
            roles.setdefault(col, []).append(f"{label} {name!r}")
    if schema.time_column is not None:
        roles.setdefault(schema.time_column, []).append("time")
    if schema.episode_column is not None:
        roles.setdefault(schema.episode_column, []).append("episode id")
    return roles


def _episodes_from_file(path: Path, root: Path, schema: DatasetSchema) -> list[Episode]:
    df, is_csv = _read_table(path)
    source = _relative(path, root)
    roles = _column_roles(schema)
    missing = [c for c in roles if c not in df.columns]
    if missing:
        desc = ", ".join(f"{c!r} ({' / '.join(roles[c])})" for c in missing)
        raise DataError(
            f"file '{path}': missing column(s) {desc}; available columns are "
            f"{list(df.columns)}. Fix the column names in the schema or in the file."
        )
    n = len(df)
    if n == 0:
        raise DataError(f"file '{path}' has no data rows; remove it or fill it")

    # episode blocks
    ids: np.ndarray | None = None
    if schema.episode_column is not None:
        ids = _episode_ids(df, schema.episode_column, _Locator(path, is_csv, None))
        change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
        starts = np.concatenate([[0], change]).astype(int)
        block_ids = [str(ids[s]) for s in starts]
        first_start: dict[str, int] = {}
        for s, b in zip(starts, block_ids, strict=True):
            if b in first_start:
                raise DataError(
                    f"file '{path}', column {schema.episode_column!r}: the rows of episode "
                    f"{b!r} are not contiguous (they start at row {first_start[b]} and again at "
                    f"row {int(s)}). Sort the file by episode, then time, or give separate "
                    "runs separate ids."
                )
            first_start[b] = int(s)
        blocks = list(zip(block_ids, starts, [*starts[1:], n], strict=True))
        loc = _Locator(path, is_csv, ids, first_start)
    else:
        blocks = [(_strip_suffix(source), 0, n)]
        loc = _Locator(path, is_csv, None)

    # numeric channels, checked for NaN/inf over the whole file
    value_cols = list(dict.fromkeys(
        [*schema.states.values(), *schema.controls.values(), *schema.extras.values()]
        + ([schema.time_column] if schema.time_column is not None else [])
    ))
    values = np.stack([_to_float(df, c, loc) for c in value_cols], axis=1)
    _check_finite(values, value_cols, loc)
    col_index = {c: k for k, c in enumerate(value_cols)}
    xs = values[:, [col_index[c] for c in schema.states.values()]]
    us = values[:, [col_index[c] for c in schema.controls.values()]]
    if schema.time_column is not None:
        t_all = values[:, col_index[schema.time_column]]
    else:
        t_all = None

    episodes = []
    for ep_id, a, b in blocks:
        if t_all is not None:
            t = t_all[a:b]
            _check_time(t, schema.sample_time, schema.time_tolerance, schema.time_column,
                        lambda k, c, a=a: loc(a + k, c))
        else:
            t = np.arange(b - a, dtype=np.float64) * schema.sample_time
        episodes.append(Episode(
            id=ep_id,
            t=t.copy(),
            states=xs[a:b].copy(),
            controls=us[a:b].copy(),
            extras={name: values[a:b, col_index[c]].copy() for name, c in schema.extras.items()},
            source=source,
        ))
    return episodes


# --------------------------------------------------------------------------------------
# public functions
# --------------------------------------------------------------------------------------
def load_dataset(path: str | os.PathLike[str], model: DynamicsModel,
                 min_length: int = 2) -> Dataset:
    """Load and check a dataset described by a schema file.

    Args:
        path: a schema file (``.json``/``.toml``) or a folder containing ``schema.json`` or
            ``schema.toml``.
        model: the dynamics model; the schema must name exactly its states and controls.
            The returned arrays follow the model's state/control order.
        min_length: minimum number of samples per episode (pass history + horizon).

    Returns:
        The dataset, episodes in file order (files as listed in the schema, glob matches in
        natural order), then order of first appearance within a file.

    Raises:
        DataError: for a bad or mismatching schema, no matched files, unreadable files or
            unsupported extensions, missing columns, non-numeric/NaN/inf values,
            non-increasing or non-uniform time, non-contiguous or duplicate episode ids, and
            episodes shorter than ``min_length``; the message names the file, column and row
            (or episode) and what to do.
    """
    if isinstance(min_length, bool) or not isinstance(min_length, int | np.integer) \
            or min_length < 1:
        raise DataError(f"min_length must be an integer >= 1, got {min_length!r}")
    schema_file = find_schema_file(path)
    schema = DatasetSchema.load(schema_file)
    try:
        schema = schema.ordered_for(model)
    except DataError as e:
        raise DataError(f"schema file '{schema_file}': {e}") from None
    root = schema_file.parent
    episodes: list[Episode] = []
    where: dict[str, Path] = {}
    for f in _resolve_files(schema, schema_file):
        for ep in _episodes_from_file(f, root, schema):
            if ep.id in where:
                raise DataError(
                    f"duplicate episode id {ep.id!r}: in file '{where[ep.id]}' and in file "
                    f"'{f}'. Episode ids must be unique across files; rename one of them."
                )
            where[ep.id] = f
            episodes.append(ep)
    short = [ep for ep in episodes if len(ep) < min_length]
    if short:
        ep = short[0]
        others = (f"; {len(short) - 1} other episode(s) are too short as well"
                  if len(short) > 1 else "")
        raise DataError(
            f"file '{where[ep.id]}', episode {ep.id!r}: {len(ep)} samples, but at least "
            f"{min_length} are required (history + horizon){others}. Remove the short "
            "episodes or use a shorter history/horizon."
        )
    return Dataset(schema, tuple(episodes))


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
        loc = _Locator(ep.source or "<memory>", False, None, label="episode " + repr(ep.id)
                       + " from")
        chans = np.concatenate([ep.t[:, None], ep.states, ep.controls,
                                *[v[:, None] for v in ep.extras.values()]], axis=1)
        names = ["t", *schema.states, *schema.controls, *ep.extras]
        _check_finite(chans, names, loc)
        _check_time(ep.t, schema.sample_time, schema.time_tolerance, "t", loc)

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
    out_schema.save(folder / "schema.json")
    return folder
