"""Every exception the package defines has one root; the user-facing ones keep their builtin
bases, so ``except ValueError`` and friends still catch them."""

import importlib
import inspect
import pkgutil

import pytest

import hypermpc
from hypermpc.errors import ConfigError, HyperMPCError, UserError


def _modules():
    for info in pkgutil.walk_packages(hypermpc.__path__, "hypermpc."):
        yield importlib.import_module(info.name)


def _defined_exceptions():
    """The exception classes (not warnings) defined in hypermpc's modules."""
    found = {}
    for module in _modules():
        for obj in vars(module).values():
            if (inspect.isclass(obj) and issubclass(obj, BaseException)
                    and not issubclass(obj, Warning) and obj.__module__ == module.__name__):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return found


def test_every_error_class_derives_from_the_root():
    found = _defined_exceptions()
    assert len(found) >= 10, sorted(found)  # the walk sees the package, not an empty list
    outside = sorted(name for name, cls in found.items() if not issubclass(cls, HyperMPCError))
    assert not outside, f"error classes outside HyperMPCError: {outside}"


@pytest.mark.parametrize("name, builtin", [
    ("hypermpc.data.DataError", ValueError),
    ("hypermpc.training.checkpoint.CheckpointError", RuntimeError),
    ("hypermpc._io.LockedError", RuntimeError),
    ("hypermpc.experiment.ChoiceError", LookupError),
    ("hypermpc.models.ModelError", LookupError),
    ("hypermpc._refs.ObjectReferenceError", LookupError),
    ("hypermpc.experiment.executors.ExecutorUnavailable", RuntimeError),
    ("hypermpc.experiment.pipeline.RunExists", RuntimeError),
    ("hypermpc.errors.ConfigError", ValueError),
])
def test_user_errors_keep_their_builtin_base(name, builtin):
    module, _, attr = name.rpartition(".")
    cls = getattr(importlib.import_module(module), attr)
    assert issubclass(cls, UserError) and issubclass(cls, builtin)


def test_training_and_solver_failures_are_not_user_errors():
    from hypermpc.mpc import MPCSolveError
    from hypermpc.training import TrainingDiverged

    for cls in (TrainingDiverged, MPCSolveError):
        assert issubclass(cls, HyperMPCError) and issubclass(cls, RuntimeError)
        assert not issubclass(cls, UserError)


def test_a_config_error_is_still_a_value_error():
    from hypermpc.training.config import TrainConfig

    with pytest.raises(ValueError, match="lr must be > 0") as caught:
        TrainConfig(epochs=1, lr=0.0)
    assert isinstance(caught.value, ConfigError)
