"""Load datasets of logged episodes (CSV or Parquet plus a schema file); saving is in
:mod:`hypermpc.data.saving`.

Two layouts are supported (the README's "Your own data"):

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

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import hypermpc.data.planned as planned_io
from hypermpc.data._checks import (
    Locator,
    check_finite,
    check_scale,
    check_time,
    episode_ids,
    to_float,
)
from hypermpc.data._files import read_table, relative, resolve_files, strip_suffix
from hypermpc.data.schema import (
    DataError,
    DatasetSchema,
    find_schema_file,
)

if TYPE_CHECKING:
    from hypermpc.models import DynamicsModel

__all__ = ["DataError", "Episode", "Dataset", "load_dataset", "PLANNED_FILE", "SAVED_FILE"]

SAVED_FILE = "episodes.parquet"
"""File name written by :func:`hypermpc.data.save_dataset`."""
PLANNED_FILE = "planned.npz"
"""Beside the schema: the planned controls of a closed-loop log (:attr:`Episode.planned`)."""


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
        planned: for a closed-loop log, ``[T, H_p, nu]`` the planned controls the predictor
            was given at each sample (on the sample grid, float32), beside the applied
            ``controls``; None for other data.

    Raises:
        DataError: if the array shapes are inconsistent.
    """

    id: str
    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = ""
    planned: np.ndarray | None = None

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
        if self.planned is not None:
            p = np.asarray(self.planned, dtype=np.float32)
            if p.ndim != 3 or p.shape[0] != n or p.shape[2] != u.shape[1]:
                raise DataError(f"episode {self.id!r}: planned must have shape [T={n}, H, "
                                f"nu={u.shape[1]}], got {p.shape}")
            set_(self, "planned", p)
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
# reading one file
# --------------------------------------------------------------------------------------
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


def _episodes_from_file(path: Path, root: Path, schema: DatasetSchema,
                        strict: bool) -> list[Episode]:
    df, is_csv = read_table(path)
    source = relative(path, root)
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
        ids = episode_ids(df, schema.episode_column, Locator(path, is_csv, None))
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
        loc = Locator(path, is_csv, ids, first_start)
    else:
        blocks = [(strip_suffix(source), 0, n)]
        loc = Locator(path, is_csv, None)

    # numeric channels, checked for NaN/inf and implausible magnitudes over the whole file
    channel_cols = list(dict.fromkeys(
        [*schema.states.values(), *schema.controls.values(), *schema.extras.values()]))
    value_cols = channel_cols + ([schema.time_column] if schema.time_column is not None else [])
    values = np.stack([to_float(df, c, loc) for c in value_cols], axis=1)
    check_finite(values, value_cols, loc)
    # not the time column: absolute timestamps are large next to t = 0 legitimately
    check_scale(values[:, :len(channel_cols)], channel_cols, loc, strict)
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
            check_time(t, schema.sample_time, schema.time_tolerance, schema.time_column,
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
                 min_length: int = 2, *, strict: bool = False) -> Dataset:
    """Load and check a dataset described by a schema file.

    Args:
        path: a schema file (``.json``/``.toml``) or a folder containing ``schema.json`` or
            ``schema.toml``.
        model: the dynamics model; the schema must name exactly its states and controls.
            The returned arrays follow the model's state/control order.
        min_length: minimum number of samples per episode (pass history + horizon).
        strict: reject a file with an implausible value (a state, control or extra more than
            ``1e6`` times the typical magnitude of its column in that file) instead of
            warning with :class:`DataWarning`.

    Returns:
        The dataset, episodes in file order (files as listed in the schema, glob matches in
        natural order), then order of first appearance within a file.

    Raises:
        DataError: for a bad or mismatching schema, no matched files, unreadable files or
            unsupported extensions, missing columns, non-numeric/NaN/inf values,
            non-increasing or non-uniform time, non-contiguous or duplicate episode ids, and
            episodes shorter than ``min_length``, and with ``strict`` implausible values;
            the message names the file, column and row (or episode) and what to do.

    Warns:
        DataWarning: for each column of a file with an implausible value (unless ``strict``),
            naming the file, column, row and value.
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
    for f in resolve_files(schema, schema_file):
        for ep in _episodes_from_file(f, root, schema, strict):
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
    if (root / PLANNED_FILE).exists():
        episodes = planned_io.attach(root / PLANNED_FILE, episodes, schema)
    return Dataset(schema, tuple(episodes))
