"""The software environment a result was produced with (recorded in runs and results)."""

from __future__ import annotations

import importlib.metadata
import platform

__all__ = ["environment", "PACKAGES"]

PACKAGES = ("hypermpc", "jax", "jaxlib", "equinox", "optax", "numpy", "scipy", "casadi",
            "mujoco", "pandas", "pyarrow")
"""Packages whose versions can change the numbers."""


def environment() -> dict:
    """Python, platform and the versions of :data:`PACKAGES` (None if not installed)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {"python": platform.python_version(), "platform": platform.platform(),
            "machine": platform.machine(), "packages": versions}
