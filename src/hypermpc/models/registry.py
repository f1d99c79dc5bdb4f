"""The model registry: built-in models by name, users' models by name or reference.

A run directory stores its model's name, the reference it was loaded from (for a user's
model: ``path/to/file.py:NAME`` or ``package.module:NAME``) and its signature (names of
states, controls and parameters). :func:`resolve_model` finds the same model again in
another process, or says why it cannot.
"""

from __future__ import annotations

from collections.abc import Mapping

from hypermpc._refs import ObjectReferenceError, load_object, normalise_reference
from hypermpc.errors import UserError
from hypermpc.models._base import DynamicsModel

__all__ = ["MODELS", "ModelError", "register_model", "get_model", "model_reference",
           "model_signature", "resolve_model", "check_model"]

MODELS: dict[str, DynamicsModel] = {}
"""Registered models by name."""
_SOURCES: dict[str, str] = {}


class ModelError(UserError, LookupError):
    """A model name or reference that cannot be resolved, or a model that does not match.

    Raised when a model is looked up or loaded (:func:`get_model`, :func:`resolve_model`,
    :func:`check_model`): an unknown name, a reference that names no ``DynamicsModel``, a
    user's dynamics that raise or return the wrong shape, a model that changed since a run
    was written. The message says which; the user fixes the name or the model's file, or
    retrains.
    """


def _user_frames(exc: BaseException) -> str:
    """The traceback's frames outside hypermpc, JAX and the standard library: the user's."""
    import os
    import sysconfig
    import traceback

    skip = tuple(os.path.dirname(p) for p in (__file__,)) + (
        sysconfig.get_paths()["stdlib"], sysconfig.get_paths()["purelib"],
        os.path.dirname(os.path.dirname(__file__)))
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if not os.path.abspath(f.filename).startswith(skip)]
    return "".join(traceback.format_list(frames)).rstrip()


def check_model(model: DynamicsModel, source: str | None = None) -> None:
    """Check a user's model once, when it is loaded: its dynamics run on a state, control and
    the nominal parameters of the declared sizes and return one derivative per state.

    The check traces the function (``jax.eval_shape``): it computes nothing, so it finds
    what a model does wrong for every input (a wrong number of outputs, an exception) but not
    NaN at particular values (training reports those).

    Raises:
        ModelError: the dynamics raise (the message has the model's reference, the exception
            and the user's own frames of the traceback) or return the wrong shape or dtype.
    """
    import jax
    import jax.numpy as jnp

    where = source or model.name
    args = (jax.ShapeDtypeStruct((model.nx,), jnp.float32),
            jax.ShapeDtypeStruct((model.nu,), jnp.float32),
            jnp.asarray(model.nominal, jnp.float32))
    try:
        out = jax.eval_shape(model.f_jax, *args)
    except Exception as exc:  # the user's code: any exception is theirs to see
        frames = _user_frames(exc)
        raise ModelError(
            f"{where}: the dynamics raised {type(exc).__name__}: {exc}"
            + (f"\n{frames}" if frames else "")
            + f"\n(called with x [{model.nx}], u [{model.nu}] and the nominal θ; fix the "
            "model's dynamics function)") from None
    shape = getattr(out, "shape", None)
    if shape != (model.nx,):
        names = ", ".join(model.state_names)
        raise ModelError(f"{where}: the dynamics returned shape {shape}, but the model has "
                         f"{model.nx} states ({names}); return one derivative per state, "
                         f"e.g. ops.stack([...]) of {model.nx} values")
    if not jnp.issubdtype(out.dtype, jnp.floating):
        raise ModelError(f"{where}: the dynamics returned {out.dtype} values; return floats")


def model_signature(model: DynamicsModel) -> dict[str, list[str]]:
    """Names of the states, controls and parameters, in order (stored with every run)."""
    return {"states": list(model.state_names), "controls": list(model.control_names),
            "parameters": list(model.parameter_names)}


def register_model(model: DynamicsModel, source: str | None = None) -> DynamicsModel:
    """Make ``model`` known by its name (``source``: the reference it can be imported by).

    Raises:
        ModelError: another, different model is registered under the same name.
    """
    if not isinstance(model, DynamicsModel):
        raise ModelError(f"register_model expects a DynamicsModel, got {type(model).__name__}")
    known = MODELS.get(model.name)
    if known is not None and known is not model and \
            model_signature(known) != model_signature(model):
        raise ModelError(f"a different model named {model.name!r} is already registered; "
                         "give yours another name")
    MODELS[model.name] = model
    if source is not None:
        _SOURCES[model.name] = normalise_reference(source)
    return model


def model_reference(model: DynamicsModel) -> str | None:
    """The reference a registered user model was loaded from (None for built-in ones)."""
    return _SOURCES.get(model.name)


def get_model(name: str) -> DynamicsModel:
    """A registered model by name, or one named by ``file.py:NAME`` / ``module:NAME``."""
    if name in MODELS:
        return MODELS[name]
    if ":" in name:
        return resolve_model(name.rpartition(":")[2], source=name)
    raise ModelError(f"unknown model {name!r}; registered models are {sorted(MODELS)} (a "
                     "model of your own: path/to/file.py:NAME or package.module:NAME)")


def resolve_model(name: str, source: str | None = None,
                  signature: Mapping[str, list[str]] | None = None) -> DynamicsModel:
    """The model a run directory names, imported from ``source`` if not registered.

    Args:
        name: the model's name.
        source: reference to import it from when it is not registered.
        signature: expected state/control/parameter names (checked when given).

    Raises:
        ModelError: not registered and no importable source, not a DynamicsModel, or a
            signature that differs.
    """
    model = MODELS.get(name)
    if model is None:
        if source is None:
            raise ModelError(f"model {name!r} is not registered; it is not built in, so "
                             "register it (hypermpc.models.register_model) or name it as "
                             "path/to/file.py:NAME")
        try:
            model = load_object(source)
        except ObjectReferenceError as exc:
            raise ModelError(f"model {name!r}: {exc}") from None
        # a reference to a user's system stands for the system's model
        model = getattr(model, "model", model)
        if not isinstance(model, DynamicsModel):
            raise ModelError(f"{source} is a {type(model).__name__}, not a DynamicsModel")
        if model.name != name:
            raise ModelError(f"{source} defines the model {model.name!r}, not {name!r}")
        check_model(model, source)
        register_model(model, source)
    if signature is not None and dict(signature) != model_signature(model):
        raise ModelError(f"model {name!r} has changed since the run was written: states, "
                         f"controls, parameters were {dict(signature)}, now "
                         f"{model_signature(model)}; retrain")
    return model
