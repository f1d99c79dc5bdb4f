"""HyperMPC: the closed loop of Algorithm 1 for any predictor.

Each control step

1. builds HyperPM's planned-control input from the previous plan, shifted by one step and
   resampled onto the training grid (:func:`~hypermpc.mpc.buffers.planned_controls`);
2. asks the parameter source for θ_0 … θ_{N−1} at the MPC's intervals (a trained predictor
   through :class:`PredictorParameters`, or any callable — e.g. an oracle);
3. solves the OCP warm-started from the shifted previous plan;
4. returns the plan; the caller applies its first control and reports what was applied with
   :meth:`HyperMPC.observe`, which slides the history buffer.

The loop never branches on the predictor type: constant models, HyperDynamics, HyperPM and
its ablation all go through the same ``(history, planned controls) -> θ`` call. HyperPM's
inference time and the solve time are measured separately on every step.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hypermpc.mpc.buffers import HistoryBuffer, check_finite, planned_controls
from hypermpc.mpc.grid import step_or_intervals
from hypermpc.mpc.solver import MPCSolver, Plan, SolveStatus

__all__ = ["HyperMPC", "PredictorParameters", "StepInfo", "ParameterSource"]

ParameterSource = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``(history_states [T_o, nx], history_controls [T_o, nu], planned [H, nu]) -> θ [N, P]``."""
StageData = Callable[[np.ndarray, np.ndarray, "Plan | None"], np.ndarray]
"""``(θ [N, P], x0 [nx], previous plan or None) -> [N, P']`` the OCP's stage parameters:
the predictor's θ with what the task knows besides it appended (e.g. the track's
curvature along the plan)."""


class PredictorParameters:
    """A trained predictor as the MPC's parameter source.

    θ_k is held over MPC interval ``k`` (see :mod:`hypermpc.mpc.ocp`), so the trajectory is
    sampled at the interval midpoints ``t_k + ½·h_k`` — the best constant over the interval
    (HyperPM's B-spline is a function of time, so any grid works).
    Past the trained horizon ``(H − 1)·sample_time`` the parameters return to θ_const.

    Args:
        predictor: a trained :class:`~hypermpc.predictors.Predictor`.
        n_nodes: the MPC's ``N``.
        dt: the MPC's interval, s (may differ from the training sample time), or its ``N``
            interval lengths (a non-uniform grid, :attr:`OCP.intervals`).
        sample_time: the training sample time, s.
        horizon: ``H``, predicted samples per training window (planned controls length).
        delay: the MPC's node 0 lies this long after the measurement the history ends
            with, s (a task that compensates an actuation delay, :attr:`Task.delay`).
    """

    def __init__(self, predictor, *, n_nodes: int, dt, sample_time: float,
                 horizon: int, delay: float = 0.0):
        from hypermpc.predictors.inference import parameter_trajectory_fn

        self.predictor = predictor
        self.horizon = horizon
        steps = step_or_intervals(dt, n_nodes)
        times = delay + ((np.arange(n_nodes) + 0.5) * steps if isinstance(steps, float)
                         else np.cumsum(steps) - 0.5 * steps)
        self._fn = parameter_trajectory_fn(predictor, times, (horizon - 1) * sample_time)
        self._dtype = np.asarray(predictor.theta_const).dtype

    def __call__(self, history_states, history_controls, planned) -> np.ndarray:
        theta = self._fn(np.asarray(history_states, self._dtype),
                         np.asarray(history_controls, self._dtype),
                         np.asarray(planned, self._dtype))
        return np.asarray(theta, dtype=float)  # blocks until the result is ready

    @property
    def theta_const(self) -> np.ndarray:
        return np.asarray(self.predictor.theta_const, dtype=float)


@dataclass(frozen=True)
class StepInfo:
    """What happened in one control step.

    Attributes:
        theta: ``[N, P]`` parameters given to the solver.
        status: the solver's :class:`~hypermpc.mpc.solver.SolveStatus`.
        solve_s: wall time of the solve, s.
        inference_s: wall time of the parameter source (planned controls included), s.
        theta_out_of_range: a stage's θ left a parameter's declared range (a negative
            ``positive=True`` parameter, which an unbounded predictor such as HyperDynamics
            can give; the solver used it as given).
        planned: ``[H, nu]`` the planned controls the parameter source was given.
    """

    theta: np.ndarray
    status: SolveStatus
    solve_s: float
    inference_s: float
    theta_out_of_range: bool = False
    planned: np.ndarray | None = None


class HyperMPC:
    """Algorithm 1: predictor → stage-wise parameters → MPC, every control step.

    Args:
        solver: a built :class:`~hypermpc.mpc.solver.MPCSolver` (stage-wise θ).
        parameters: the parameter source, e.g. :class:`PredictorParameters`.
        history_length: ``T_o`` of the training windows.
        planned_length: ``H``, the planned-control samples the source expects.
        sample_time: the training sample time, s (also the period :meth:`observe` is
            called with).
        plan_controls: ``plan -> [N, nu]`` the controls the plan applies from each node, in
            the predictor's control units (default ``plan.u``; the pendulum MPC, whose
            control is dτ/dt, returns the torque column ``plan.x[1:, 2]``).
        nu: controls of the predictor's model (history and planned controls).
        delay: how long after the measurement the OCP's node 0 lies, s (the planned
            controls are taken from the previous plan accordingly).
        stage_data: the OCP's stage parameters from the predictor's θ (:data:`StageData`;
            None: θ itself).
        initial_guess: ``x0 -> Plan | None``, the solver's guess at an episode's first step
            (None: its cold start).
    """

    def __init__(self, solver: MPCSolver, parameters: ParameterSource, *, history_length: int,
                 planned_length: int, sample_time: float, nu: int,
                 plan_controls: Callable[[Plan], np.ndarray] | None = None,
                 delay: float = 0.0, stage_data: StageData | None = None,
                 initial_guess: Callable[[np.ndarray], Plan | None] | None = None):
        if not solver.ocp.stage_parameters:
            raise ValueError("HyperMPC needs an OCP with stage_parameters=True")
        self.solver = solver
        self.parameters = parameters
        self.history_length = history_length
        self.planned_length = planned_length
        self.sample_time = sample_time
        self.nu = nu
        self.plan_controls = plan_controls or (lambda plan: plan.u)
        self.delay, self.stage_data = float(delay), stage_data
        self.initial_guess = initial_guess
        self.buffer: HistoryBuffer | None = None

    def reset(self, state, control=None) -> None:
        """Start an episode at ``state`` (the predictor's state, e.g. ``[q, dq]``).

        The history is pre-filled with ``state`` and ``control`` (default zero: the system
        at rest there), and the solver forgets its previous plan.

        Raises:
            ValueError: NaN or inf in ``state`` or ``control``.
        """
        check_finite("state", np.asarray(state, dtype=float))
        self.buffer = HistoryBuffer(self.history_length, state, self.nu, control)
        self.solver.reset()

    def planned(self, guess: Plan | None = None) -> np.ndarray:
        """``[H, nu]`` planned controls from the previous plan; on an episode's first step
        from the first step's guess (``guess``), or without one the last control of the
        history held (not zeros: a zero wheel speed or thrust is a plan no one made)."""
        plan, shift = self.solver.last_plan, 1
        if plan is None:
            if guess is None:
                return np.tile(self.buffer.controls[-1], (self.planned_length, 1))
            plan, shift = guess, 0
        return planned_controls(self.plan_controls(plan), self.solver.ocp.intervals,
                                self.planned_length, self.sample_time, shift=shift,
                                delay=self.delay)

    def step(self, x0, x_ref) -> tuple[Plan, StepInfo]:
        """One control step from the MPC state ``x0`` towards ``x_ref``.

        Returns:
            ``(plan, info)``; on a failed solve ``plan`` is the shifted previous plan.
        """
        if self.buffer is None:
            raise RuntimeError("call reset(state) before the first step")
        guess = (self.initial_guess(np.asarray(x0, float))
                 if self.initial_guess is not None and self.solver.last_plan is None else None)
        start = time.perf_counter()
        planned = self.planned(guess)
        theta = self.parameters(self.buffer.states, self.buffer.controls, planned)
        inference = time.perf_counter() - start
        outside = bool(np.any(np.asarray(theta)[..., self.solver.ocp.model.positive_mask[
            :np.shape(theta)[-1]]] < 0))
        stage = (theta if self.stage_data is None
                 else self.stage_data(np.asarray(theta), np.asarray(x0, float),
                                      self.solver.last_plan))
        plan, status = self.solver.solve(x0, stage, x_ref, warm_start=guess, check_range=False)
        return plan, StepInfo(theta, status, status.solve_time_s, inference, outside, planned)

    def observe(self, state, control) -> None:
        """Record that ``control`` was applied from ``state`` (after each step).

        Raises:
            RuntimeError: before :meth:`reset`.
            ValueError: a wrong shape, or NaN/inf in ``state`` or ``control``.
        """
        if self.buffer is None:
            raise RuntimeError("call reset(state) before observe")
        self.buffer.push(state, control)
