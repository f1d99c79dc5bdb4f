"""Files: atomic writes, strict JSON, and locks on the folders a command writes.

Nothing already written is lost if a process dies mid-write (a temporary file is renamed
into place); files get the permissions the umask gives a normally created file; JSON is
strict (no ``NaN``/``Infinity``, which strict parsers reject); a folder being written by one
command cannot be written by a second one at the same time.
"""

from __future__ import annotations

import datetime
import fcntl
import json
import math
import os
import socket
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hypermpc.errors import UserError

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "atomic_write_json",
           "json_safe", "read_json", "FolderLock", "LockedError", "LOCK_FILE"]

LOCK_FILE = ".hypermpc.lock"
"""The lock file a writing command holds in its output folder."""


def _file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path: str | os.PathLike, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into place.

    Args:
        path: final file path (its folder is created if needed).
        write: writes the content to the given temporary path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp",
                                        dir=path.parent)
    except OSError as exc:
        raise _named(exc, path) from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        os.chmod(tmp, _file_mode())  # mkstemp creates 0600 whatever the umask
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _named(exc, path) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` naming the file being written (a full disk's error names no file)."""
    if exc.filename:
        return exc
    return type(exc)(exc.errno, exc.strerror or str(exc), str(path))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def json_safe(obj: Any) -> Any:
    """Plain JSON types: numpy values converted, NaN/±inf as ``None``, tuples as lists."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as strict JSON (see :func:`json_safe`) atomically."""
    return atomic_write_text(path, json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")


def read_json(path: str | os.PathLike, error: type[Exception] = ValueError) -> Any:
    """Read a JSON file; a missing, unreadable or corrupt file raises ``error`` naming it."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise error(f"{path} does not exist") from None
    except OSError as exc:
        raise error(f"{path} cannot be read: {exc.strerror}") from None
    try:
        return json.loads(text)
    except ValueError as exc:
        raise error(f"{path} is not valid JSON ({exc}); the file is truncated or corrupt"
                    ) from None


class LockedError(UserError, RuntimeError):
    """Another process holds the lock on a folder this command wants to write.

    Raised by :class:`FolderLock` on entry; the message names the folder and the process
    that holds it. The user waits for that command to finish or chooses another folder.
    """


class FolderLock:
    """An exclusive lock on a folder while a command writes it (``with FolderLock(dir):``).

    The lock is an ``flock`` on ``<folder>/.hypermpc.lock``, released by the operating
    system when the process ends however it ends, so a killed command never leaves a stale
    lock. The file records who holds it, for the message a second writer gets.

    Args:
        folder: the folder (created if needed).
        what: what the folder is, for messages (``"run directory"``, ``"dataset"``).
    """

    def __init__(self, folder: str | os.PathLike, what: str = "folder"):
        self.folder, self.what = Path(folder), what
        self._fd: int | None = None

    @property
    def path(self) -> Path:
        return self.folder / LOCK_FILE

    def acquire(self) -> FolderLock:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, _file_mode())
        except OSError as exc:
            raise LockedError(f"{self.folder}: cannot write the {self.what} here "
                              f"({exc.strerror}); choose another --out") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 4096).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise LockedError(f"{self.folder}: the {self.what} is being written by {holder}; "
                              "wait for it to finish or choose another --out") from None
        info = (f"pid {os.getpid()} on {socket.gethostname()} since "
                f"{datetime.datetime.now().isoformat(timespec='seconds')} "
                f"({' '.join(Path(a).name if i == 0 else a for i, a in enumerate(sys.argv))})")
        os.ftruncate(fd, 0)
        os.write(fd, info.encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    @staticmethod
    def is_held(folder: str | os.PathLike) -> bool:
        """True while some process holds the lock on ``folder``."""
        path = Path(folder) / LOCK_FILE
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        finally:
            os.close(fd)
        return False

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
