"""Native code for CasADi functions: generated C compiled once, cached by its content.

CasADi evaluates SX functions in a virtual machine; the same function compiled to C is
much faster, which is what a real-time MPC step needs (the per-stage
linearisation of a 13-state model). The C code is generated into a cache folder, compiled
with the system's C compiler (``$CC`` or ``cc``) into a shared library named by the hash of
the code, and loaded with ``casadi.external``; another process, or the next build of the
same OCP, loads the library without compiling again. Without a C compiler (or with
``HYPERMPC_COMPILE=0``) the function is returned as it is and evaluated by the virtual
machine: slower, with the same results.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["compiled", "compiler", "cache_folder", "native_library"]

FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off")
"""``-ffp-contract=off``: no fused multiply-adds, so the compiled code rounds exactly as the
virtual machine does."""


def compiler() -> str | None:
    """The C compiler to use, or None (none found, or ``HYPERMPC_COMPILE=0``)."""
    if os.environ.get("HYPERMPC_COMPILE", "1") == "0":
        return None
    return shutil.which(os.environ.get("CC", "cc"))


def cache_folder() -> Path:
    """``$HYPERMPC_CACHE`` or ``~/.cache/hypermpc/casadi``."""
    root = os.environ.get("HYPERMPC_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "hypermpc" / "casadi"


def compiled(fn: ca.Function) -> tuple[ca.Function, bool]:
    """``(fn as native code, True)``, or ``(fn, False)`` when it cannot be compiled.

    Raises nothing on a missing or failing compiler: the function then runs in CasADi's
    virtual machine.
    """
    library = native_library(fn)
    if library is None:
        return fn, False
    try:
        return ca.external(fn.name(), str(library)), True
    except RuntimeError:
        return fn, False


def native_library(fn: ca.Function) -> Path | None:
    """The shared library of ``fn``'s generated C code (CasADi's C API, symbol
    ``fn.name()``), compiled once and cached; None without a working C compiler."""
    cc = compiler()
    if cc is None:
        return None
    folder = cache_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
            source = Path(tmp) / f"{fn.name()}.c"
            generator = ca.CodeGenerator(str(source.name))
            generator.add(fn)
            generator.generate(str(Path(tmp)) + os.sep)
            code = source.read_bytes()
            digest = hashlib.sha256(code + " ".join(FLAGS).encode()).hexdigest()[:20]
            library = folder / f"{fn.name()}_{digest}.so"
            if not library.exists():
                built = Path(tmp) / library.name
                subprocess.run([cc, *FLAGS, str(source), "-o", str(built), "-lm"],
                               check=True, capture_output=True, timeout=600)
                os.replace(built, library)  # atomic: a concurrent build loads either copy
        return library
    except (OSError, subprocess.SubprocessError, RuntimeError):
        return None
