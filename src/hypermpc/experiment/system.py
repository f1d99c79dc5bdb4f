"""What a system declares: model, data, presets, predictors, closed-loop tasks, report.

A system module builds one :class:`System` and nothing else of the pipeline: the engine
(:mod:`hypermpc.experiment`) trains, evaluates, runs the closed loops and writes results and
report the same way for every system.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from hypermpc.experiment._choice import ChoiceError, choose
from hypermpc.experiment.checks import Check
from hypermpc.experiment.presets import (  # re-exported: where declarations import them from
    TRAIN_FIELDS,
    WINDOW_FIELDS,
    Preset,
    sweep_fields,
    with_override,
    with_window,
)
from hypermpc.models import DynamicsModel
from hypermpc.predictors import PAPER_REFERENCE, PREDICTOR_NAMES

__all__ = ["with_override", "with_window", "sweep_fields", "TRAIN_FIELDS", "WINDOW_FIELDS",
           "Preset", "Option", "DataSource",
           "Oracle", "ClosedLoopFigure", "ClosedLoop", "ParameterFigure", "PredictionFigures",
           "Section", "Study", "System", "WindowClass", "ChoiceError"]


@dataclass(frozen=True)
class Option:
    """A command-line option a system adds to ``generate`` or a task adds to ``control``.

    Attributes:
        flag: the option, e.g. ``"--nodes"``.
        help: its help text.
        field: the settings field (task) or keyword (generator) the value sets.
        type: ``int``, ``float``, ``str``, ``bool`` (a flag) or a tuple of choices.
        minimum: smallest accepted value of a number.
        apply: ``(settings, value) -> settings`` instead of setting ``field`` (e.g. a flag
            that switches something off); called only when the option is given.
    """

    flag: str
    help: str
    field: str | None = None
    type: Any = float
    minimum: float | None = None
    apply: Callable[[Any, Any], Any] | None = None

    def __post_init__(self) -> None:
        if (self.field is None) == (self.apply is None):
            raise ValueError(f"option {self.flag}: give exactly one of field and apply")

    @property
    def dest(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")

    def applied(self, settings, value):
        """``settings`` (a dataclass or a dict) with this option's value."""
        if self.apply is not None:
            return self.apply(settings, value)
        if isinstance(settings, dict):
            return {**settings, self.field: value}
        return replace(settings, **{self.field: value})


@dataclass(frozen=True)
class DataSource:
    """Where a system's data come from.

    Attributes:
        generate: ``generate(out_dir, n_episodes, seed, **options) -> Path`` for simulated
            systems (writes the user-data format), None for logs only.
        options: extra ``generate`` options (their ``field`` is a keyword of ``generate``).
        load: ``load(path, min_length) -> Dataset`` for logs in a fixed format without a
            schema file; None: ``path`` is a dataset folder or schema file (the README's user-data
            format).
        fixed_split: episode ids per split for data with a published split; None: 70/20/10
            by episode with the preset's seed.
        default_path: the data used when none is given and nothing is generated.
        help: what ``--data`` is, for ``--help``.
    """

    generate: Callable[..., Path] | None = None
    options: tuple[Option, ...] = ()
    load: Callable[[Path, int], Any] | None = None
    fixed_split: Mapping[str, tuple[str, ...]] | None = None
    default_path: Callable[[], Path | None] | None = None
    help: str = "dataset folder (with schema.json/.toml) or schema file"


@dataclass(frozen=True)
class Oracle:
    """An MPC-only controller that reads the plant's hidden state (:meth:`Task.oracle`).

    Attributes:
        name: the controller's name (e.g. ``oracle``).
        base: the predictor whose trained θ_const it starts from.
        data: ``generate`` keywords of the base's own data (e.g. ``{"backlash": False}``),
            or None to use the experiment's run of ``base``.
        episodes: episodes of that data per preset (default: the preset's).
    """

    name: str
    base: str
    data: Mapping[str, Any] | None = None
    episodes: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class ClosedLoopFigure:
    """The closed-loop figures: trajectories of every controller, θ of one predictor.

    Attributes:
        channels: ``(state column, label)`` plotted per episode.
        target, target_period: per channel a reference line (None: none), repeated every
            period (e.g. 2π for an unwrapped angle).
        shade: hidden plant signal shaded where it is 0 in the θ figure (None: none).
        shade_label: its legend entry.
        relative_to_reference: plot each channel minus the task's reference of the step
            (tracking errors; for references that span far more than the errors).
        parameters_of: the controller whose θ is plotted (None: no θ figure).
        parameter_rows: the θ rows plotted (None: all).
        needed: ``(episode, period) -> [T, P]`` the θ the model would have needed at each
            step (NaN where unknown), drawn over the predicted θ; None: not drawn.
        needed_label: its legend entry.
        n_show: episodes shown.
    """

    channels: tuple[tuple[int, str], ...]
    target: tuple[float | None, ...] | None = None
    target_period: tuple[float | None, ...] | None = None
    shade: str | None = None
    shade_label: str = ""
    relative_to_reference: bool = False
    parameters_of: str | None = None
    parameter_rows: tuple[int, ...] | None = None
    needed: Callable | None = None
    needed_label: str = ""
    n_show: int = 3


@dataclass(frozen=True)
class ClosedLoop:
    """A closed-loop task of a system and the controllers compared on it.

    Attributes:
        name: task name (``swingup``).
        title: report heading.
        task: the :class:`~hypermpc.mpc.closed_loop.Task` class, built from settings.
        settings: preset name -> settings dataclass.
        controllers: predictor and oracle names, in table order.
        oracles: the oracle controllers among them.
        options: extra ``control`` options (their ``field`` is a settings field).
        paper: the paper's closed-loop numbers by controller (``cost``, ``success``, ...).
        checks: claims about the ``mpc`` section.
        describe: ``settings -> markdown`` paragraph for the report.
        figure: what the closed-loop figures show.
        needs_data: the task takes its episodes from the data (``task(settings, test
            episodes)``, e.g. references to track); otherwise ``task(settings)``.
    """

    name: str
    title: str
    task: Callable[[Any], Any]
    settings: Mapping[str, Any]
    controllers: tuple[str, ...]
    oracles: tuple[Oracle, ...] = ()
    options: tuple[Option, ...] = ()
    paper: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    checks: tuple[Check, ...] = ()
    describe: Callable[[Any], str] | None = None
    figure: ClosedLoopFigure | None = None
    needs_data: bool = False

    def settings_for(self, preset: str):
        try:
            return self.settings[preset]
        except KeyError:
            return choose("preset", preset, self.settings, f"task {self.name!r}")

    def oracle(self, name: str) -> Oracle | None:
        return next((o for o in self.oracles if o.name == name), None)


@dataclass(frozen=True)
class ParameterFigure:
    """Predicted θ over the horizon of the shown test windows, one figure per predictor.

    Attributes:
        predictors: the predictors drawn (those evaluated).
        filename: the figure's file name; ``{name}`` stands for the predictor's.
        signal: ``(context, windows) -> [W, H]`` a signal of the data over every test
            window's horizon, drawn in a row under θ (None: no such row).
        signal_label: its axis label.
        needed: ``(context, windows) -> [W, H, P]`` the θ the model would have needed (NaN
            where unknown), drawn over the predicted θ (None: not drawn).
        title, label: the figure's title and the predicted θ's legend entry (``{name}``: the
            predictor's; None: the plot's defaults).
        options: further keywords of
            :func:`~hypermpc.evaluation.figures.plot_parameter_trajectories` (``show``, ...).
    """

    predictors: tuple[str, ...]
    filename: str
    signal: Callable[[Any, Any], Any] | None = None
    signal_label: str = ""
    needed: Callable[[Any, Any], Any] | None = None
    title: str | None = None
    label: str | None = None
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PredictionFigures:
    """The prediction figures: every table model's rollout on a few test windows beside the
    truth, and the θ of some predictors on the same windows.

    Attributes:
        choose: ``(context, windows) -> [window index]`` the windows shown, by a rule on the
            data and never on a model's error (usually
            :func:`~hypermpc.experiment.figures.pick_windows` of a score).
        margin, states, relative: the rollout figure's y margin, rows and the states drawn
            relative to the window's start
            (:func:`~hypermpc.experiment.figures.rollout_figure`).
        label: ``(context, windows, index) -> str`` a window's title (None: its index,
            episode and first sample).
        parameters: the θ figures.
    """

    choose: Callable[[Any, Any], list[int]]
    margin: float
    states: tuple[int, ...] | None = None
    relative: tuple[int, ...] = ()
    label: Callable[[Any, Any, int], str] | None = None
    parameters: tuple[ParameterFigure, ...] = ()


@dataclass(frozen=True)
class Section:
    """A report section only this system has, with the numbers it adds to results.json.

    Attributes:
        key: its key in ``results.json``.
        title: its markdown heading.
        compute: ``context -> dict`` (keys starting with ``_`` are kept for ``figures``
            but not stored), or None when it cannot be computed for this run.
        render: ``(stored section, results) -> markdown lines``, from results only.
        figures: ``(context, computed section) -> [Path]``.
    """

    key: str
    title: str
    compute: Callable[[Any], dict | None]
    render: Callable[[dict, dict], list[str]]
    figures: Callable[[Any, dict], list[Path]] | None = None


@dataclass(frozen=True)
class WindowClass:
    """A class of test windows the paired comparisons are also made in, e.g. those where
    the planned torque reverses and the pendulum's gears part.

    Attributes:
        name: its label in results and tables.
        select: ``windows -> [N] bool``, from the windows' data only (never a model's error).
    """

    name: str
    select: Callable[[Any], Any]


@dataclass(frozen=True)
class Study:
    """A study beyond the main experiment (``hypermpc study SYSTEM NAME``), e.g. a sweep.

    Attributes:
        name: its name on the command line.
        help: one line for ``--help``.
        run: ``(system, preset name, out folder, settings dict, *, pool, log) -> results``
            (the study writes its own files into the folder and runs its jobs on ``pool``, the
            command's :class:`~hypermpc.experiment.jobs.JobPool`).
        options: its command-line options (``field``: a key of the settings dict).
        defaults: the settings dict before options.
    """

    name: str
    help: str
    run: Callable[..., dict]
    options: tuple[Option, ...] = ()
    defaults: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class System:
    """One experiment system.

    Attributes:
        name: CLI name.
        title: report title.
        model: the analytic model its predictors are trained on.
        state_weights: loss/metric weight per state.
        presets: preset name -> :class:`Preset`.
        data: where the data come from.
        reference: the predictor improvements are measured against.
        table: predictor names of the prediction table, in order (other trained variants
            such as ablation runs appear in the system's sections).
        paper: the paper's prediction numbers by predictor (``error``, ``improvement``).
        paper_title: the paper's table the prediction table is compared with.
        description: what the data and the error are, for the report (no measurements).
        checks: claims about the ``prediction`` section.
        tasks: closed-loop tasks.
        sections: the system's own report sections.
        proposed: the predictor the paired comparison is about (the paper's method): the
            fraction of test windows where its error is lower than each other table
            model's (None: no paired comparison).
        prediction_figures: the rollout and θ figures of the test windows (None: none).
        figures: ``context -> [Path]`` the system's own figures, after those.
        docs: the file in the repository that explains decisions and differences.
        studies: studies beyond the main experiment (``hypermpc study``).
        window_classes: classes of test windows in which a sweep also compares each value's
            errors with its first value's, window by window (:class:`WindowClass`).
        source: the reference the system was loaded from (a user's system), else None.
    """

    name: str
    title: str
    model: DynamicsModel
    state_weights: tuple[float, ...]
    presets: Mapping[str, Preset]
    data: DataSource = field(default_factory=DataSource)
    reference: str = PAPER_REFERENCE
    table: tuple[str, ...] = PREDICTOR_NAMES
    paper: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    paper_title: str = ""
    description: str = ""
    checks: tuple[Check, ...] = ()
    tasks: tuple[ClosedLoop, ...] = ()
    sections: tuple[Section, ...] = ()
    proposed: str | None = None
    prediction_figures: PredictionFigures | None = None
    figures: Callable[[Any], list[Path]] | None = None
    docs: str | None = None
    studies: tuple[Study, ...] = ()
    window_classes: tuple[WindowClass, ...] = ()
    source: str | None = None

    def __post_init__(self) -> None:
        if len(self.state_weights) != self.model.nx:
            raise ValueError(f"system {self.name!r}: {len(self.state_weights)} state weights "
                             f"for the {self.model.nx} states of {self.model.name!r}")

    @property
    def ref(self) -> str:
        """What names this system in another process: its source, else its name."""
        return self.source or self.name

    def preset(self, name: str) -> Preset:
        try:
            return self.presets[name]
        except KeyError:
            return choose("preset", name, self.presets, f"system {self.name!r}")

    def study(self, name: str) -> Study:
        for study in self.studies:
            if study.name == name:
                return study
        return choose("study", name, [s.name for s in self.studies], f"system {self.name!r}")

    def task(self, name: str | None = None) -> ClosedLoop:
        if not self.tasks:
            raise ChoiceError(f"system {self.name!r} has no closed-loop task")
        if name is None:
            return self.tasks[0]
        for t in self.tasks:
            if t.name == name:
                return t
        return choose("task", name, [t.name for t in self.tasks], f"system {self.name!r}")

    def results_key(self, task: str) -> str:
        """The ``results.json`` key of a task's summaries: ``mpc`` for the first task."""
        names = [t.name for t in self.tasks]
        return "mpc" if names and names[0] == task else f"mpc_{task}"

    @property
    def predictor_names(self) -> tuple[str, ...]:
        """Every predictor name of every preset (table order first)."""
        names = dict.fromkeys(n for n in self.table if any(n in p.names for p in
                                                           self.presets.values()))
        for p in self.presets.values():
            names.update(dict.fromkeys(p.all_names))
        return tuple(names)
