"""The roots of hypermpc's exceptions: what the user can fix, and what is hypermpc's bug.

Every exception hypermpc defines derives from :class:`HyperMPCError`, so a caller can
catch the package's errors at once. Below it, :class:`UserError` marks the errors whose
cause is the user's input — a file, an argument, a setting, a folder another command
holds — and whose message names the thing and the fix. The command line prints a
:class:`UserError` as one ``error: ...`` line (exit 2); any other exception is a bug in
hypermpc and keeps its full traceback.

Each error also keeps the builtin base it had before the root existed (a ``DataError``
is still a ``ValueError``, a ``CheckpointError`` still a ``RuntimeError``), so code that
catches the builtin keeps working. The classes live beside the code that raises them;
the main ones:

- :class:`UserError`

  - :class:`ConfigError` (``ValueError``): an invalid option, argument or setting.
  - :class:`hypermpc.data.DataError` (``ValueError``): a malformed dataset, schema, log or
    split file.
  - :class:`hypermpc.training.checkpoint.CheckpointError` (``RuntimeError``): a run
    directory that is missing, corrupt or of something else; its subclass
    :class:`hypermpc.experiment.pipeline.RunExists` (a folder holds a run the command would
    replace).
  - :class:`hypermpc._io.LockedError` (``RuntimeError``): another command writes the folder.
  - :class:`hypermpc.experiment.ChoiceError` (``LookupError``): an unknown system, preset,
    predictor, task or oracle.
  - :class:`hypermpc.models.ModelError` (``LookupError``): a model that cannot be resolved
    or whose dynamics are broken.
  - :class:`hypermpc._refs.ObjectReferenceError` (``LookupError``): a ``file.py:NAME``
    reference that cannot be imported.
  - :class:`hypermpc.experiment.executors.ExecutorUnavailable` (``RuntimeError``): Ray is
    not installed or no cluster answers.

- :class:`hypermpc.training.TrainingDiverged` (``RuntimeError``): the loss became NaN/inf;
  an outcome of training, not a mistake in the input (the command line exits 3).
- :class:`hypermpc.mpc.MPCSolveError` (``RuntimeError``): a solve failed on a solver
  built with ``raise_on_failure=True``.

Internal invariants (array shapes inside the numerical core, a job graph that names an
unknown job) stay plain ``ValueError``/``TypeError``: reaching one is a bug, and its
traceback is what a report needs.
"""

from __future__ import annotations

__all__ = ["HyperMPCError", "UserError", "ConfigError"]


class HyperMPCError(Exception):
    """The root of every exception hypermpc defines.

    Catch it to handle any error of the package; catch :class:`UserError` for only the
    ones the user can fix by changing the input.
    """


class UserError(HyperMPCError):
    """An error in the user's input: a file, an argument, a setting, a folder in use.

    Raised where the input is checked, with a message that names the input, says what was
    expected and what was found, and suggests the fix. The command line prints it as one
    ``error: ...`` line and exits with 2; the user changes the input and runs again.
    """


class ConfigError(UserError, ValueError):
    """An invalid option, argument or setting (a command-line option, a preset field set
    by ``sweep --set``, a task or simulator setting, a combination that excludes itself).

    Raised when the settings are built, before any long work starts; the message names the
    option or field and its valid range. The user passes a valid value. It is a
    ``ValueError`` too, so ``except ValueError`` keeps catching it.
    """
