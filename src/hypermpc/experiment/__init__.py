"""The experiment engine: systems as declarations, one pipeline, one closed loop.

A system is a :class:`System` (model, data source, presets, predictor variants,
closed-loop tasks, checks, report sections), registered by name or named by reference.
:func:`reproduce` runs any system's experiment; :mod:`.pipeline` trains and evaluates
single runs; the closed loop itself is :mod:`hypermpc.mpc.closed_loop`.
"""

from hypermpc.experiment.checks import Check, evaluate_checks, render_checks
from hypermpc.experiment.registry import get_system, register_system, system_names, system_of
from hypermpc.experiment.reproduction import reproduce
from hypermpc.experiment.system import (
    ChoiceError,
    ClosedLoop,
    ClosedLoopFigure,
    DataSource,
    Option,
    Oracle,
    Preset,
    Section,
    Study,
    System,
)

__all__ = ["Check", "evaluate_checks", "render_checks", "get_system", "register_system",
           "system_names", "system_of", "ChoiceError", "ClosedLoop", "ClosedLoopFigure",
           "DataSource", "Option", "Oracle", "Preset", "Section", "Study", "System", "reproduce"]

