"""Finding and reading the data files a dataset schema names (CSV or Parquet)."""

from __future__ import annotations

import glob
import os
import re
from pathlib import Path

import pandas as pd

from hypermpc.data.schema import DataError, DatasetSchema

CSV_SUFFIXES = (".csv", ".csv.gz")
PARQUET_SUFFIXES = (".parquet", ".pq")
DEFAULT_PATTERNS = tuple(f"*{s}" for s in CSV_SUFFIXES + PARQUET_SUFFIXES)


def natural_key(path: Path) -> list[object]:
    parts = re.split(r"(\d+)", str(path))
    return [int(p) if p.isdigit() else p for p in parts]


def strip_suffix(name: str) -> str:
    low = name.lower()
    for s in CSV_SUFFIXES + PARQUET_SUFFIXES:
        if low.endswith(s):
            return name[: -len(s)]
    return name


def relative(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def has_magic(pattern: str) -> bool:
    return any(c in pattern for c in "*?[")


def resolve_files(schema: DatasetSchema, schema_file: Path) -> list[Path]:
    root = schema_file.parent
    patterns = schema.files or DEFAULT_PATTERNS
    out: list[Path] = []
    for pat in patterns:
        full = os.path.join(root, pat)
        if has_magic(pat):
            matches = [Path(m) for m in glob.glob(full, recursive=True) if os.path.isfile(m)]
        else:
            matches = [Path(full)] if os.path.isfile(full) else []
        matches = [m for m in matches if m.resolve() != schema_file.resolve()]
        if not matches and schema.files and not has_magic(pat) and os.path.islink(full):
            raise DataError(
                f"schema file '{schema_file}': file {pat!r} in 'files' is a broken symbolic "
                f"link (to {os.readlink(full)!r}, which does not exist); point the link at "
                "the data file or list the file itself")
        if not matches and schema.files:
            what = "pattern" if has_magic(pat) else "file"
            raise DataError(
                f"schema file '{schema_file}': {what} {pat!r} in 'files' matched no file in "
                f"'{root}'; fix the name/pattern (it is relative to the schema's folder)"
            )
        for m in sorted(matches, key=natural_key):
            if m not in out:
                out.append(m)
    if not out:
        raise DataError(
            f"schema file '{schema_file}': no data files matched in '{root}' (looked for "
            f"{list(patterns)}); put the CSV/Parquet files next to the schema or list them in "
            "the schema's 'files'"
        )
    return out


def read_table(path: Path) -> tuple[pd.DataFrame, bool]:
    name = path.name.lower()
    if name.endswith(CSV_SUFFIXES):
        kind, is_csv = "CSV", True
    elif name.endswith(PARQUET_SUFFIXES):
        kind, is_csv = "Parquet", False
    else:
        raise DataError(
            f"file '{path}': unsupported file type; supported extensions are "
            f"{list(CSV_SUFFIXES + PARQUET_SUFFIXES)} — convert the file or remove it from "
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
