"""The contract of a dataset folder written by hypermpc: never replaced without asking,
and a generated one records how it was generated (``generation.json``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from hypermpc._io import LOCK_FILE, FolderLock, atomic_write_json, json_safe, read_json
from hypermpc.data.loading import SAVED_FILE
from hypermpc.data.schema import SCHEMA_FILE_NAMES, DataError

__all__ = ["prepare_dataset_folder", "generated_dataset", "GENERATION_FILE"]

GENERATION_FILE = "generation.json"


def prepare_dataset_folder(folder: str | Path, overwrite: bool = False) -> Path:
    """Make ``folder`` ready for a new dataset (call it while holding the folder's lock).

    Raises:
        DataError: the folder holds a dataset and ``overwrite`` is False, or it holds
            other files (which are never deleted).
    """
    folder = Path(folder)
    ours = {SAVED_FILE, GENERATION_FILE, *SCHEMA_FILE_NAMES}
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


def generated_dataset(folder: str | Path, generate: Callable[..., Path], n_episodes: int,
                      seed: int, options: dict, *, overwrite: bool = False,
                      reuse: bool = True) -> tuple[Path, bool]:
    """Generate a dataset into ``folder``, or keep the one there if it was made alike.

    Args:
        folder: the dataset folder (locked while it is written).
        generate: ``generate(folder, n_episodes, seed, **options)``.
        n_episodes, seed, options: what the dataset is made of.
        overwrite: replace a dataset generated otherwise.
        reuse: keep a dataset generated with the same ``n_episodes``, ``seed``, ``options``.

    Returns:
        ``(folder, generated)``: ``generated`` is False when the dataset there was kept.

    Raises:
        DataError: the folder holds a dataset made otherwise (or by hand) and not
            ``overwrite``, or files that are not a dataset.
    """
    folder = Path(folder)
    record = json_safe({"n_episodes": n_episodes, "seed": seed, "options": options})
    with FolderLock(folder, "dataset"):
        stored = folder / GENERATION_FILE
        if reuse and stored.exists() and (folder / SCHEMA_FILE_NAMES[0]).exists() and \
                read_json(stored, DataError) == record:
            return folder, False
        if (folder / SCHEMA_FILE_NAMES[0]).exists() and not overwrite:
            made = read_json(stored, DataError) if stored.exists() else "by hand"
            if made == record:
                raise DataError(f"{folder} already holds this dataset (generated with the same "
                                f"settings, {record}); use it as it is, pass --overwrite to "
                                "generate it again, or choose another --out")
            raise DataError(f"{folder} holds a dataset generated with {made}, not {record}; "
                            "pass --overwrite to generate it again or choose another --out")
        prepare_dataset_folder(folder, overwrite=True)
        generate(folder, n_episodes, seed, **options)
        atomic_write_json(stored, record)
    return folder, True
