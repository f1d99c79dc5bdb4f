"""The system registry: built-in systems, registered ones, and users' systems by reference.

Built-in systems are declared as entry points of the group ``hypermpc.systems`` (see
``pyproject.toml``), so nothing here names one. ``SYSTEM`` on the command line is a
registered name or a reference ``path/to/file.py:NAME`` / ``package.module:NAME`` to a
:class:`~hypermpc.experiment.system.System` or to a bare
:class:`~hypermpc.models.DynamicsModel`, which gets the default system
(:func:`hypermpc.experiment.defaults.default_system`).
"""

from __future__ import annotations

import importlib.metadata

from hypermpc._refs import ObjectReferenceError, is_reference, load_object, normalise_reference
from hypermpc.experiment.system import ChoiceError, System
from hypermpc.models import MODELS, DynamicsModel, register_model
from hypermpc.models.registry import check_model

__all__ = ["ENTRY_POINT_GROUP", "register_system", "get_system", "system_names", "system_of"]

ENTRY_POINT_GROUP = "hypermpc.systems"
_SYSTEMS: dict[str, System] = {}
_BY_REFERENCE: dict[str, System] = {}
_loaded_entry_points = False


def register_system(system: System) -> System:
    """Make ``system`` available by its name (``get_system``, the command line).

    Raises:
        ChoiceError: another system with that name is registered.
    """
    if not isinstance(system, System):
        raise ChoiceError(f"register_system expects a System, got {type(system).__name__}")
    known = _SYSTEMS.get(system.name)
    if known is not None and known is not system:
        raise ChoiceError(f"a system named {system.name!r} is already registered")
    _SYSTEMS[system.name] = system
    return system


def _load_entry_points() -> None:
    global _loaded_entry_points
    if _loaded_entry_points:
        return
    _loaded_entry_points = True
    for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if entry.name in _SYSTEMS:
            continue
        system = entry.load()
        if not isinstance(system, System) or system.name != entry.name:
            raise ChoiceError(f"entry point {entry.name} = {entry.value} is not a System "
                              f"named {entry.name!r}")
        register_system(system)


def system_names() -> list[str]:
    """Names of every registered (and built-in) system."""
    _load_entry_points()
    return list(_SYSTEMS)


def get_system(name: str) -> System:
    """A system by name or reference (see the module docstring).

    Raises:
        ChoiceError: unknown name, or a reference that cannot be imported or names neither
            a System nor a DynamicsModel.
    """
    if name in _SYSTEMS:
        return _SYSTEMS[name]
    if is_reference(name):
        return _from_reference(name)
    _load_entry_points()
    if name in _SYSTEMS:
        return _SYSTEMS[name]
    raise ChoiceError(f"unknown system {name!r}; choose one of {system_names()}, or name your "
                      "own as path/to/file.py:NAME (a System or a DynamicsModel)")


def _from_reference(reference: str) -> System:
    from dataclasses import replace

    from hypermpc.experiment.defaults import default_system

    reference = normalise_reference(reference)
    if reference in _BY_REFERENCE:
        return _BY_REFERENCE[reference]
    try:
        obj = load_object(reference)
    except ObjectReferenceError as exc:
        raise ChoiceError(str(exc)) from None
    if isinstance(obj, DynamicsModel):
        check_model(obj, reference)
        register_model(obj, reference)
        system = default_system(obj, source=reference)
    elif isinstance(obj, System):
        if MODELS.get(obj.model.name) is not obj.model:  # a model of the user's, not built in
            check_model(obj.model, reference)
            register_model(obj.model, reference)
        system = obj if obj.source == reference else replace(obj, source=reference)
    else:
        raise ChoiceError(f"{reference} is a {type(obj).__name__}; SYSTEM must name a "
                          "hypermpc System or DynamicsModel")
    _BY_REFERENCE[reference] = system
    return system


def system_of(config) -> System:
    """The system a run directory's configuration was trained under."""
    return get_system(config.system_source or config.system)
