"""The dataset schema: which file columns hold a model's states, controls and extras.

A schema is a small JSON or TOML file next to the data. Example (TOML)::

    model = "pendulum"
    sample_time = 0.01          # s
    time_column = "t"
    files = ["episode_*.csv"]   # relative to this file's folder; CSV or Parquet

    [states]                    # model state name -> column
    q = "q"
    dq = "dq"

    [controls]                  # model control name -> column
    tau = "u"

    [extras]                    # optional extra channels (hidden simulator state, ...)
    backlash = "backlash"

    [units]                     # optional, channel name -> unit
    q = "rad"

The same keys in JSON form a flat object with nested objects for ``states``, ``controls``,
``extras`` and ``units``. ``episode_column`` names a column holding an episode (run) id when
several episodes share one file; leave it out for one file per episode.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hypermpc._io import atomic_write
from hypermpc.errors import UserError

if TYPE_CHECKING:
    from hypermpc.models import DynamicsModel

__all__ = ["DataError", "DataWarning", "DatasetSchema", "find_schema_file", "SCHEMA_FILE_NAMES"]

SCHEMA_FILE_NAMES = ("schema.json", "schema.toml")
"""File names :func:`find_schema_file` looks for inside a dataset folder."""


_KIND_LABEL = {"states": "state", "controls": "control", "extras": "extra"}


class DataError(UserError, ValueError):
    """A dataset, schema, log or split file is malformed or does not fit the run.

    Raised while data are read and checked; the message names the file, column, row or
    episode and what to do. The user fixes the data (or picks the right folder).
    """


class DataWarning(UserWarning):
    """A dataset loads but holds values that are almost certainly wrong; says where and why."""


def _check_mapping(name: str, value: Any, *, required: bool) -> dict[str, str]:
    if not isinstance(value, Mapping):
        raise DataError(
            f"schema field {name!r} must be a mapping of name -> column (a JSON object or "
            f"TOML table), got {type(value).__name__}: {value!r}"
        )
    out: dict[str, str] = {}
    for key, col in value.items():
        if not isinstance(key, str) or not key:
            raise DataError(f"schema field {name!r}: names must be non-empty strings, got {key!r}")
        if not isinstance(col, str) or not col:
            raise DataError(
                f"schema field {name!r}: the column for {key!r} must be a non-empty string, "
                f"got {col!r}"
            )
        out[key] = col
    if required and not out:
        raise DataError(f"schema field {name!r} is empty; map at least one name to a column")
    return out


def _check_optional_column(name: str, value: Any) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise DataError(
            f"schema field {name!r} must be a non-empty column name or null/absent, got {value!r}"
        )
    return value


def _check_positive_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DataError(f"schema field {name!r} must be a number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise DataError(f"schema field {name!r} must be a finite number > 0, got {value!r}")
    return value


@dataclass(frozen=True)
class DatasetSchema:
    """Maps the columns of a dataset's files to a model's states, controls and extras.

    Attributes:
        model: name of the model the data is for (informative; the loader checks the state
            and control *names* against the model it is given, not this name).
        sample_time: sample period of the logs [s], > 0.
        states: model state name -> column name. Must name exactly the model's states.
        controls: model control name -> column name. Must name exactly the model's controls.
        extras: extra channel name -> column (e.g. hidden simulator state for the oracle,
            history inputs or plots). Channel names must differ from state/control names.
        time_column: column holding the time [s]; ``None`` means the rows are taken as
            uniformly sampled at ``sample_time`` from t = 0.
        episode_column: column holding an episode (run) id; ``None`` means one file per
            episode (the episode id is then the file's path without its extension).
        files: file names or glob patterns relative to the schema file's folder (absolute
            paths also work); ``.csv`` or ``.parquet``. Empty means every ``*.csv`` and
            ``*.parquet`` file directly in that folder.
        units: channel name (state, control or extra) or time column -> unit, for reports.
        time_tolerance: relative tolerance on each time step: a step ``dt`` is accepted when
            ``|dt - sample_time| <= time_tolerance * sample_time`` (plus the float rounding
            of the time stamps themselves).

    Raises:
        DataError: on any invalid field, with a message naming it.
    """

    model: str
    sample_time: float
    states: dict[str, str]
    controls: dict[str, str]
    extras: dict[str, str] = field(default_factory=dict)
    time_column: str | None = "t"
    episode_column: str | None = None
    files: tuple[str, ...] = ()
    units: dict[str, str] = field(default_factory=dict)
    time_tolerance: float = 1e-6

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.model, str) or not self.model:
            raise DataError(f"schema field 'model' must be a non-empty string, got {self.model!r}")
        set_(self, "sample_time", _check_positive_float("sample_time", self.sample_time))
        set_(self, "states", _check_mapping("states", self.states, required=True))
        set_(self, "controls", _check_mapping("controls", self.controls, required=True))
        set_(self, "extras", _check_mapping("extras", self.extras, required=False))
        set_(self, "units", _check_mapping("units", self.units, required=False))
        set_(self, "time_column", _check_optional_column("time_column", self.time_column))
        set_(self, "episode_column", _check_optional_column("episode_column", self.episode_column))
        tol = self.time_tolerance
        if isinstance(tol, bool) or not isinstance(tol, int | float) or not (
            math.isfinite(tol) and tol >= 0
        ):
            raise DataError(f"schema field 'time_tolerance' must be a number >= 0, got {tol!r}")
        set_(self, "time_tolerance", float(tol))

        files = self.files
        if isinstance(files, str):
            files = (files,)
        if not isinstance(files, list | tuple) or not all(
            isinstance(f, str) and f for f in files
        ):
            raise DataError(
                f"schema field 'files' must be a list of file names or glob patterns, "
                f"got {self.files!r}"
            )
        set_(self, "files", tuple(files))

        # channel names must be unique across states, controls and extras
        seen: dict[str, str] = {}
        for kind in ("states", "controls", "extras"):
            for name in getattr(self, kind):
                if name in seen:
                    raise DataError(
                        f"schema: channel name {name!r} appears in both {seen[name]!r} and "
                        f"{kind!r}; channel names must be unique"
                    )
                seen[name] = kind
        if self.time_column is not None and self.time_column == self.episode_column:
            raise DataError(
                f"schema: time_column and episode_column are both {self.time_column!r}; "
                "they must be different columns"
            )
        for special, col in (("time_column", self.time_column),
                             ("episode_column", self.episode_column)):
            if col is None:
                continue
            for kind in ("states", "controls", "extras"):
                for name, c in getattr(self, kind).items():
                    if c == col:
                        raise DataError(
                            f"schema: column {col!r} is the {special} and also the column of "
                            f"{_KIND_LABEL[kind]} {name!r}; use different columns"
                        )
        valid_unit_keys = set(seen) | ({self.time_column} if self.time_column else set())
        unknown = sorted(set(self.units) - valid_unit_keys)
        if unknown:
            columns = {c: (kind, name) for kind in ("states", "controls", "extras")
                       for name, c in getattr(self, kind).items()}
            hints = [f"{u!r} is the column of the {_KIND_LABEL[columns[u][0]]} named "
                     f"{columns[u][1]!r} here: the keys of 'states', 'controls' and 'extras' "
                     f"are the model's names (is {columns[u][1]!r} meant to be {u!r}?)"
                     for u in unknown if u in columns]
            raise DataError(
                f"schema field 'units' names unknown channels {unknown}; its keys are the "
                f"channel names {sorted(valid_unit_keys)}" + ("; " + "; ".join(hints)
                                                              if hints else ""))

    # --- names -------------------------------------------------------------------------
    @property
    def state_names(self) -> tuple[str, ...]:
        """State names in schema order."""
        return tuple(self.states)

    @property
    def control_names(self) -> tuple[str, ...]:
        """Control names in schema order."""
        return tuple(self.controls)

    @property
    def extra_names(self) -> tuple[str, ...]:
        """Extra channel names in schema order."""
        return tuple(self.extras)

    # --- model check -------------------------------------------------------------------
    def check_against(self, model: DynamicsModel) -> None:
        """Check that the schema names exactly the model's states and controls.

        Args:
            model: the dynamics model the data will be used with.

        Raises:
            DataError: naming the missing and extra state/control names and the model's
                expected lists.
        """
        problems = []
        for kind, have, want in (("states", self.states, model.state_names),
                                 ("controls", self.controls, model.control_names)):
            missing = [n for n in want if n not in have]
            extra = [n for n in have if n not in want]
            if missing or extra:
                parts = []
                if missing:
                    parts.append(f"missing {missing}")
                if extra:
                    parts.append(f"unknown {extra}")
                problems.append(
                    f"{kind}: {' and '.join(parts)} (model {model.name!r} expects {kind} "
                    f"{list(want)})"
                )
        if problems:
            raise DataError(
                f"schema for model {self.model!r} does not match model {model.name!r}: "
                + "; ".join(problems)
                + ". Edit the schema's 'states'/'controls' so that their keys are exactly the "
                "model's names (the values are your column names)."
            )

    def ordered_for(self, model: DynamicsModel) -> DatasetSchema:
        """Return a copy whose ``states``/``controls`` follow the model's order.

        Args:
            model: a model the schema matches (see :meth:`check_against`).

        Returns:
            The reordered schema.

        Raises:
            DataError: if the schema does not match the model.
        """
        self.check_against(model)
        return _replace(
            self,
            states={n: self.states[n] for n in model.state_names},
            controls={n: self.controls[n] for n in model.control_names},
        )

    # --- (de)serialisation -------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The schema as a JSON-ready dict (``files`` as a list)."""
        d = asdict(self)
        d["files"] = list(self.files)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "schema") -> DatasetSchema:
        """Build a schema from a parsed JSON/TOML mapping.

        Args:
            data: the mapping.
            source: where it came from, used in error messages.

        Returns:
            The validated schema.

        Raises:
            DataError: on unknown keys (naming the valid ones), missing required keys or
                invalid values.
        """
        if not isinstance(data, Mapping):
            raise DataError(f"{source}: the schema must be an object/table, got "
                            f"{type(data).__name__}")
        valid = [f.name for f in fields(cls)]
        unknown = [k for k in data if k not in valid]
        if unknown:
            raise DataError(
                f"{source}: unknown schema key(s) {unknown}; valid keys are {valid}"
            )
        required = [f.name for f in fields(cls)
                    if f.default is MISSING and f.default_factory is MISSING]
        missing = [k for k in required if k not in data]
        if missing:
            raise DataError(
                f"{source}: missing required schema key(s) {missing}; required keys are "
                f"{required}"
            )
        try:
            return cls(**dict(data))
        except DataError as e:
            raise DataError(f"{source}: {e}") from None

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DatasetSchema:
        """Read a schema from a ``.json`` or ``.toml`` file (or a folder holding one).

        Args:
            path: the schema file, or a dataset folder containing ``schema.json`` or
                ``schema.toml``.

        Returns:
            The validated schema.

        Raises:
            DataError: if the file is missing, unreadable, has another extension, or holds
                an invalid schema.
        """
        p = find_schema_file(path)
        suffix = p.suffix.lower()
        try:
            if suffix == ".json":
                with open(p, encoding="utf-8") as fh:
                    data = json.load(fh)
            elif suffix == ".toml":
                with open(p, "rb") as fh:
                    data = tomllib.load(fh)
            else:
                raise DataError(
                    f"schema file '{p}': unsupported extension {p.suffix!r}; use .json or .toml"
                )
        except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise DataError(f"schema file '{p}' is not valid {suffix[1:].upper()}: {e}") from None
        except OSError as e:
            raise DataError(f"cannot read schema file '{p}': {e}") from None
        return cls.from_dict(data, source=f"schema file '{p}'")

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the schema as JSON, atomically (temp file in the same folder, then rename).

        Args:
            path: target file; must end in ``.json``.

        Returns:
            The written path.

        Raises:
            DataError: if the path does not end in ``.json``.
        """
        p = Path(path)
        if p.suffix.lower() != ".json":
            raise DataError(f"DatasetSchema.save writes JSON; give a path ending in .json, "
                            f"got '{p}'")
        text = json.dumps(self.to_dict(), indent=2) + "\n"
        atomic_write(p, lambda tmp: tmp.write_text(text, encoding="utf-8"))
        return p


def _replace(schema: DatasetSchema, **changes: Any) -> DatasetSchema:
    d = {f.name: getattr(schema, f.name) for f in fields(schema)}
    d.update(changes)
    return DatasetSchema(**d)


def find_schema_file(path: str | os.PathLike[str]) -> Path:
    """Resolve a schema file path, or find ``schema.json``/``schema.toml`` in a folder.

    Args:
        path: a schema file or a dataset folder.

    Returns:
        The schema file's path.

    Raises:
        DataError: if nothing (or both candidates) is found.
    """
    p = Path(path)
    if p.is_dir():
        found = [p / n for n in SCHEMA_FILE_NAMES if (p / n).is_file()]
        if not found:
            raise DataError(
                f"folder '{p}' holds no schema file; write one of {list(SCHEMA_FILE_NAMES)} "
                "that maps your columns to the model's states and controls (see "
                "hypermpc.data.DatasetSchema)"
            )
        if len(found) > 1:
            raise DataError(
                f"folder '{p}' holds both {[f.name for f in found]}; keep only one, or pass "
                "the schema file's path"
            )
        return found[0]
    if not p.is_file():
        raise DataError(f"schema file or dataset folder '{p}' does not exist")
    return p
