"""Argument checks shared by the MuJoCo simulators of the systems."""

from __future__ import annotations

import math
import numbers

from hypermpc.errors import ConfigError

__all__ = ["check_positive", "substeps"]


def check_positive(name: str, value: float, allow_zero: bool = False) -> None:
    """Raise :class:`~hypermpc.errors.ConfigError` naming ``name`` unless ``value`` is a finite
    number > 0 (≥ 0)."""
    ok = isinstance(value, numbers.Real) and (value >= 0 if allow_zero else value > 0)
    if not (ok and math.isfinite(value)):
        raise ConfigError(f"{name} must be finite and {'>=' if allow_zero else '>'} 0, got "
                          f"{value!r}")


def substeps(sample_time: float, timestep: float) -> int:
    """Physics steps per sample; the sample time must be an integer multiple of the step."""
    check_positive("sample_time", sample_time)
    check_positive("timestep", timestep)
    k = round(sample_time / timestep)
    if k < 1 or abs(k * timestep - sample_time) > 1e-9 * sample_time:
        raise ConfigError(f"sample_time {sample_time!r} s must be an integer multiple of the "
                          f"physics timestep {timestep!r} s")
    return k
