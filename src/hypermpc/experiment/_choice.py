"""The error of an unknown name in a declaration (system, preset, predictor, task, ...)."""

from __future__ import annotations

from typing import NoReturn

from hypermpc.errors import UserError

__all__ = ["ChoiceError", "choose"]


class ChoiceError(UserError, LookupError):
    """An unknown system, preset, predictor, task, study or oracle: raised when the name is
    looked up; the message lists the valid names, one of which the user picks."""


def choose(kind: str, name: str, options, owner: str) -> NoReturn:
    """Raise the :class:`ChoiceError` of ``name``, listing ``options``."""
    raise ChoiceError(f"{owner} has no {kind} {name!r}; choose one of {list(options)}")
