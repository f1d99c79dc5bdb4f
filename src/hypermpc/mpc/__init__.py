"""Model predictive control: describe the OCP once, build a solver once, call it often.

Stage-wise parameters θ_0 … θ_{N−1} (HyperMPC) are inputs of the built solver, so changing
them never rebuilds anything and costs the same as constant parameters.
"""

from hypermpc.mpc.buffers import HistoryBuffer, planned_controls
from hypermpc.mpc.controller import HyperMPC, PredictorParameters, StepInfo
from hypermpc.mpc.grid import graded_intervals
from hypermpc.mpc.ocp import OCP
from hypermpc.mpc.options import IpoptOptions, QPInterface, RTIOptions, SQPOptions
from hypermpc.mpc.solver import (
    METHODS,
    MPCSolveError,
    MPCSolver,
    Plan,
    SolveStatus,
    build_solver,
)
from hypermpc.mpc.status import HpipmStatus, Status

__all__ = ["HistoryBuffer", "planned_controls", "HyperMPC", "PredictorParameters", "StepInfo",
           "OCP", "graded_intervals", "Plan", "SolveStatus", "MPCSolveError",
           "MPCSolver", "build_solver", "METHODS", "Status", "HpipmStatus", "RTIOptions",
           "SQPOptions", "IpoptOptions", "QPInterface"]
