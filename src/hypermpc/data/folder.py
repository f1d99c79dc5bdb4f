"""The contract of a dataset folder written by hypermpc: never replaced without asking."""

from __future__ import annotations

from pathlib import Path

from hypermpc._io import LOCK_FILE
from hypermpc.data.loading import SAVED_FILE
from hypermpc.data.schema import SCHEMA_FILE_NAMES, DataError

__all__ = ["prepare_dataset_folder"]


def prepare_dataset_folder(folder: str | Path, overwrite: bool = False) -> Path:
    """Make ``folder`` ready for a new dataset (call it while holding the folder's lock).

    Raises:
        DataError: the folder holds a dataset and ``overwrite`` is False, or it holds
            other files (which are never deleted).
    """
    folder = Path(folder)
    ours = {SAVED_FILE, *SCHEMA_FILE_NAMES}
    entries = [p for p in folder.iterdir() if p.name != LOCK_FILE] if folder.exists() else []
    others = sorted(p.name for p in entries if p.name not in ours)
    if others:
        raise DataError(f"{folder} holds other files ({', '.join(others[:5])}); write the "
                        "dataset into an empty or new folder")
    if entries and not overwrite:
        raise DataError(f"{folder} already holds a dataset; pass --overwrite to replace it "
                        "or choose another --out")
    for path in entries:
        path.unlink()
    return folder
