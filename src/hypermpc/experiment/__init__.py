"""The experiment engine: systems as declarations, one pipeline, one closed loop.

A system is a :class:`System` (model, data source, presets, predictor variants,
closed-loop tasks, checks, report sections), registered by name or named by reference;
everything a declaration is built from is importable from here.
:func:`reproduce` runs any system's experiment; :mod:`.pipeline` trains and evaluates
single runs; the closed loop itself is :mod:`hypermpc.mpc.closed_loop`.
"""

from hypermpc.experiment.anticipation import Anticipation, anticipation_section
from hypermpc.experiment.checks import Check, evaluate_checks, render_checks
from hypermpc.experiment.figures import pick_windows
from hypermpc.experiment.presets import (
    PAPER_PREDICTORS,
    TINY_TRAIN,
    PaperPredictors,
    tiny_preset,
)
from hypermpc.experiment.registry import get_system, register_system, system_names, system_of
from hypermpc.experiment.reproduction import reproduce
from hypermpc.experiment.sections import (
    BaseComparison,
    Change,
    RelativeCost,
    comparison_section,
    relative_cost_section,
)
from hypermpc.experiment.system import (
    ChoiceError,
    ClosedLoop,
    ClosedLoopFigure,
    DataSource,
    Option,
    Oracle,
    ParameterFigure,
    PredictionFigures,
    Preset,
    Section,
    Study,
    System,
    WindowClass,
)

__all__ = ["Check", "evaluate_checks", "render_checks", "get_system", "register_system",
           "system_names", "system_of", "ChoiceError", "ClosedLoop", "ClosedLoopFigure",
           "DataSource", "Option", "Oracle", "ParameterFigure", "PredictionFigures", "Preset",
           "PAPER_PREDICTORS", "PaperPredictors", "TINY_TRAIN", "tiny_preset", "Section",
           "Study", "System", "reproduce", "Anticipation", "anticipation_section",
           "BaseComparison", "Change", "RelativeCost", "comparison_section",
           "relative_cost_section", "pick_windows", "WindowClass"]
