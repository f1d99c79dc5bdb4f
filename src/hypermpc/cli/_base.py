"""The command line's shared pieces: the ``main`` group, user-error handling, the
per-system options (:class:`SystemCommand`), output-folder checks."""

from __future__ import annotations

import errno
import functools
import sys
import tempfile
from pathlib import Path

import click

__all__ = ["main", "SystemCommand", "EXIT_USAGE", "EXIT_DIVERGED", "EXIT_JOBS"]

EXIT_USAGE, EXIT_DIVERGED, EXIT_JOBS = 2, 3, 4



def _progress_factory(desc: str):
    from tqdm.auto import tqdm

    def make(total: int):
        return tqdm(total=total, desc=desc, unit="step", dynamic_ncols=True, leave=True,
                    mininterval=1.0)

    return make


def _echo(message: str) -> None:
    click.echo(message, err=True)


def _fail(message: str, code: int = EXIT_USAGE):
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def _bug_report() -> str:
    """The line an unexpected exception's traceback ends with: whose fault, and what to do."""
    from hypermpc import __version__

    return (f"This is a bug in hypermpc {__version__}, not a mistake in the input: please "
            "report it on the project's issue tracker with the command and the traceback "
            "above.")


def _user_errors(fn):
    """One line and a non-zero exit for a user error (:class:`~hypermpc.errors.UserError`,
    a ``DataWarning`` under ``--strict``, a full disk), exit 3 for a diverged training; any
    other exception is a bug in hypermpc and keeps its traceback, which ends with the line
    of :func:`_bug_report` (an exception note, so an in-process caller gets the exception
    itself)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        _CREATED.clear()
        try:
            return fn(*args, **kwargs)
        except BaseException:
            _remove_created_if_empty()
            raise
        finally:
            _CREATED.clear()

    @functools.wraps(fn)
    def reported(*args, **kwargs):
        from hypermpc.data import DataWarning
        from hypermpc.errors import UserError
        from hypermpc.training.trainer import TrainingDiverged

        try:
            return wrapper(*args, **kwargs)
        except TrainingDiverged as exc:
            _fail(str(exc), EXIT_DIVERGED)
        except (UserError, DataWarning) as exc:
            _fail(str(exc))
        except MemoryError:
            _fail("out of memory; ask for less (fewer --episodes, a smaller preset)")
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            advice = ("free some space or choose another --out" if exc.errno == errno.ENOSPC
                      else "check the path and its permissions")
            _fail(f"{where}{exc.strerror or exc}; {advice}")
        except (click.ClickException, click.exceptions.Abort, click.exceptions.Exit):
            raise  # click's own: usage errors and exits, which click prints
        except Exception as exc:
            exc.add_note(_bug_report())
            raise

    return reported


_CREATED: list[Path] = []
"""Folders the running command created (:func:`_writable_folder`)."""


def _remove_created_if_empty() -> None:
    """A command that fails leaves no folder it created and wrote nothing into (a lock file
    alone does not count)."""
    from hypermpc._io import LOCK_FILE

    for folder in reversed(_CREATED):
        try:
            entries = list(folder.iterdir())
            if all(e.name == LOCK_FILE and e.is_file() for e in entries):
                for e in entries:
                    e.unlink()
                folder.rmdir()
        except OSError:
            pass


def _writable_folder(path: str | Path, option: str = "--out") -> Path:
    """Check that ``path`` can be created and written before any long work starts."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise click.UsageError(f"{option} {path}: is a file, not a folder")
    new = [p for p in (path, *path.parents) if not p.exists()]
    try:
        path.mkdir(parents=True, exist_ok=True)
        _CREATED.extend(reversed(new))  # outermost first; removed innermost first
        with tempfile.NamedTemporaryFile(dir=path, prefix=".hypermpc-write-test-"):
            pass
    except OSError as exc:
        raise click.UsageError(f"{option} {path}: cannot write there ({exc.strerror}); "
                               "choose another folder") from None
    return path


def _click_option(option) -> click.Option:
    """A click option from a declared :class:`~hypermpc.experiment.Option`."""
    if option.type is bool:
        return click.Option([option.flag], is_flag=True, default=None, help=option.help)
    if isinstance(option.type, tuple):
        kind = click.Choice(option.type)
    elif option.type in (int, float) and option.minimum is not None:
        kind = (click.IntRange if option.type is int else click.FloatRange)(min=option.minimum)
    else:
        kind = option.type
    return click.Option([option.flag], type=kind, default=None, help=option.help)


def _apply_options(options, settings, values: dict):
    """``settings`` with the options given: every field at once (a settings class checks
    their combination, not each option against the defaults of the others), then the
    options that apply a change of their own."""
    import dataclasses

    fields, later = {}, []
    for option in options:
        value = values.pop(option.dest, None)
        if value is None:
            continue
        if option.field is not None:
            fields[option.field] = value
        else:
            later.append((option, value))
    if fields:
        settings = ({**settings, **fields} if isinstance(settings, dict)
                    else dataclasses.replace(settings, **fields))
    for option, value in later:
        settings = option.applied(settings, value)
    return settings


class SystemCommand(click.Command):
    """A command whose first argument is ``SYSTEM`` and whose options depend on it."""

    def __init__(self, *args, system_params=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.system_params = system_params or (lambda system: [])

    def _system_token(self, args: list[str]) -> str | None:
        takes_value = {name for p in self.params if isinstance(p, click.Option)
                       and not p.is_flag for name in p.opts}
        skip = False
        for token in args:
            if skip:
                skip = False
            elif token == "--":
                continue
            elif token.startswith("-"):
                skip = token in takes_value
            else:
                return token
        return None

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        from hypermpc.errors import UserError
        from hypermpc.experiment import ChoiceError, get_system

        token = self._system_token(args)
        system = None
        if token is not None:
            try:
                system = get_system(token)
            except ChoiceError as exc:
                if not any(a in ("-h", "--help") for a in args):
                    raise click.UsageError(str(exc), ctx) from None
            except UserError as exc:  # a user's file, found but broken
                _fail(str(exc))
        ctx.meta["system"] = system
        ctx.meta["system_params"] = self.system_params(system)
        return super().parse_args(ctx, args)

    def get_params(self, ctx: click.Context) -> list[click.Parameter]:
        params = super().get_params(ctx)
        return params[:-1] + ctx.meta.get("system_params", []) + params[-1:]  # --help last


def _system_arg(fn):
    return click.argument("system", metavar="SYSTEM")(fn)


def _choice(values) -> click.ParamType:
    """The choices of a known system; any name before SYSTEM is known (``--help``)."""
    return click.Choice(list(values)) if values else click.STRING


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    click.echo(f"warning: {message}", err=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="hypermpc")
@click.option("--strict", is_flag=True,
              help="Treat implausible values in logs (a value orders of magnitude beyond its "
              "channel's scale) as errors instead of warnings.")
def main(strict: bool) -> None:
    """HyperPM and HyperMPC: learn trajectories of an analytic model's parameters.

    Typical use: generate (or bring) data, train predictors, evaluate them, run one in
    closed loop, or reproduce a paper experiment with one command. `hypermpc systems`
    lists the systems, their presets, predictors and tasks.
    """
    import warnings

    from hypermpc.data import DataWarning

    # for this command only: an in-process caller (a test, a notebook) keeps its own filters
    click.get_current_context().with_resource(warnings.catch_warnings())
    warnings.showwarning = _show_warning
    if strict:
        warnings.simplefilter("error", DataWarning)


def _train_params(system) -> list[click.Parameter]:
    return [
        click.Option(["--model", "predictor"], required=True,
                     type=_choice(system.predictor_names if system else ()),
                     help="Predictor to train (`hypermpc systems` lists each system's)."),
        click.Option(["--preset"], default="quick", show_default=True,
                     type=_choice(system.presets if system else ()),
                     help="Hyper-parameter preset.")]
