"""Objects named by reference: ``path/to/file.py:NAME`` or ``package.module:NAME``.

The command line accepts a user's own dynamics model or system this way, and a run
directory stores the reference so that a later process (``evaluate``, ``control``, a
worker of the job pool) can import the same object again.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Any

from hypermpc.errors import UserError

__all__ = ["ObjectReferenceError", "is_reference", "load_object", "normalise_reference"]


class ObjectReferenceError(UserError, LookupError):
    """A ``file.py:NAME`` / ``module:NAME`` reference cannot be resolved.

    Raised by :func:`load_object` when the file or module is missing, fails to import (the
    message carries the import's exception) or lacks ``NAME``. The user fixes the path, the
    file or the name.
    """


def is_reference(text: str) -> bool:
    """True for ``something:NAME`` (a Windows drive letter alone is not a reference)."""
    head, sep, tail = text.rpartition(":")
    return bool(sep) and bool(tail) and bool(head) and len(head) > 1


def normalise_reference(text: str) -> str:
    """A file reference with an absolute path (module references are kept as they are)."""
    head, _, name = text.rpartition(":")
    if head.endswith(".py"):
        return f"{Path(head).expanduser().resolve()}:{name}"
    return text


def _import_file(path: Path):
    # One module per file path: the same file imported twice gives the same
    # module object (and so the same registered model), a worker process imports it anew.
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:12]
    module_name = f"hypermpc_user_{path.stem}_{digest}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise ObjectReferenceError(f"{path}: cannot be imported as a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[module_name]
        raise ObjectReferenceError(f"{path}: importing it failed: {type(exc).__name__}: {exc}"
                              ) from exc
    return module


def load_object(reference: str) -> Any:
    """Import the object a reference names.

    Args:
        reference: ``path/to/file.py:NAME`` (relative paths are relative to the working
            directory) or ``package.module:NAME``.

    Raises:
        ObjectReferenceError: the file or module does not exist, fails to import, or has no
            attribute ``NAME``.
    """
    if not is_reference(reference):
        raise ObjectReferenceError(f"{reference!r} is not a reference; write path/to/file.py:NAME "
                              "or package.module:NAME")
    head, _, name = reference.rpartition(":")
    if head.endswith(".py"):
        path = Path(head).expanduser().resolve()
        if not path.is_file():
            raise ObjectReferenceError(f"{reference}: no such file {path}")
        module = _import_file(path)
    else:
        try:
            module = importlib.import_module(head)
        except ImportError as exc:
            raise ObjectReferenceError(f"{reference}: cannot import module {head!r} ({exc}); is "
                                  "it installed or on PYTHONPATH?") from exc
    try:
        return getattr(module, name)
    except AttributeError:
        public = sorted(n for n in vars(module) if not n.startswith("_"))
        raise ObjectReferenceError(f"{reference}: {head} has no attribute {name!r}; it defines "
                              f"{public[:20]}") from None
