"""What HyperMPC feeds HyperPM each control step (Algorithm 1 of the paper).

* :class:`HistoryBuffer` keeps the last ``T_o`` (state, control) pairs aligned exactly as
  the training windows: at the step whose current state is ``x_i`` the history holds the
  samples ``i - T_o … i - 1`` — the current state is *not* in it, and the control of each
  row is the one applied from that row's state (``hypermpc.data.windows``).
* :func:`planned_controls` turns the previous MPC plan into HyperPM's planned-control input:
  shifted by one step (Algorithm 1: the first planned control has just been applied) and
  resampled onto the training grid.
"""

from __future__ import annotations

import numpy as np

from hypermpc.mpc.grid import step_or_intervals

__all__ = ["HistoryBuffer", "planned_controls"]


def check_finite(name: str, values: np.ndarray) -> None:
    """Raise a ValueError naming ``name`` and its values if any of them is NaN or inf.

    A NaN in the history would only surface at the next step, as a NaN θ from the predictor.
    """
    if not np.isfinite(values).all():
        raise ValueError(f"{name} contains NaN or inf: {values.tolist()}; the history needs "
                         "finite measurements, check the sensor or simulator output")


class HistoryBuffer:
    """The last ``length`` states and controls, oldest first.

    Args:
        length: ``T_o``, the history length used in training.
        initial_state: ``[nx]`` state the buffer is pre-filled with (the system is assumed
            to have been there before the first step).
        nu: number of controls.
        initial_control: ``[nu]`` the control pre-filled with it (default zero: at rest; a
            hovering drone needs its hover thrust).

    Raises:
        ValueError: ``length`` < 1 or NaN/inf in ``initial_state`` or ``initial_control``.
    """

    def __init__(self, length: int, initial_state: np.ndarray, nu: int,
                 initial_control: np.ndarray | None = None):
        if length < 1:
            raise ValueError(f"history length must be >= 1, got {length}")
        initial_state = np.asarray(initial_state, dtype=float).reshape(-1)
        check_finite("initial_state", initial_state)
        self._states = np.tile(initial_state, (length, 1))
        if initial_control is None:
            self._controls = np.zeros((length, nu))
        else:
            initial_control = np.asarray(initial_control, dtype=float).reshape(nu)
            check_finite("initial_control", initial_control)
            self._controls = np.tile(initial_control, (length, 1))

    def push(self, state: np.ndarray, control: np.ndarray) -> None:
        """Record that ``control`` was applied from ``state`` (call after each step).

        Raises:
            ValueError: a wrong shape, or NaN/inf in ``state`` or ``control``.
        """
        state = np.asarray(state, dtype=float).reshape(-1)
        control = np.asarray(control, dtype=float).reshape(-1)
        if state.shape != self._states.shape[1:] or control.shape != self._controls.shape[1:]:
            raise ValueError(
                f"push expects a state of shape {self._states.shape[1:]} and a control of "
                f"shape {self._controls.shape[1:]}, got {state.shape} and {control.shape}")
        check_finite("state", state)
        check_finite("control", control)
        self._states = np.concatenate([self._states[1:], state[None]])
        self._controls = np.concatenate([self._controls[1:], control[None]])

    @property
    def states(self) -> np.ndarray:
        """``[T_o, nx]`` states of the samples ``i - T_o … i - 1``."""
        return self._states.copy()

    @property
    def controls(self) -> np.ndarray:
        """``[T_o, nu]`` controls applied from those states."""
        return self._controls.copy()


def planned_controls(plan: np.ndarray, plan_dt, n_samples: int, sample_dt: float,
                     shift: int = 1, delay: float = 0.0) -> np.ndarray:
    """HyperPM's planned controls from the previous MPC plan.

    Args:
        plan: ``[M, nu]`` planned controls (or control-like states, e.g. the torque column
            of the pendulum MPC's state plan) at times ``k·plan_dt`` of the previous solve.
        plan_dt: the MPC's node spacing, s, or its ``[M]`` interval lengths (a non-uniform
            grid: row ``k`` is at the start of interval ``k``; the shift is by whole
            intervals).
        n_samples: ``H``, the number of planned-control samples HyperPM was trained with.
        sample_dt: the training sample time, s.
        shift: steps the plan is advanced (Algorithm 1: 1, the first control was applied).
        delay: how long after its measurement each plan starts, s (an MPC that compensates
            an actuation delay plans from the state predicted that far ahead): the current
            horizon starts ``delay`` before the previous plan's node ``shift``.

    Returns:
        ``[H, nu]`` values at ``t_j = j·sample_dt`` of the current horizon, i.e. at
        ``shift·plan_dt − delay + t_j`` of the previous plan (on a non-uniform grid: the end of its
        first ``shift`` intervals ``+ t_j``), linearly interpolated and held at the plan's
        last value beyond its end.
    """
    plan = np.asarray(plan, dtype=float)
    if plan.ndim == 1:
        plan = plan[:, None]
    if plan.shape[0] < 1:
        raise ValueError("the plan is empty")
    steps = step_or_intervals(plan_dt, plan.shape[0], "plan_dt (one length per plan row)")
    if isinstance(steps, float):
        source = np.arange(plan.shape[0]) * steps
        start = shift * steps
    else:
        source = np.concatenate([[0.0], np.cumsum(steps)[:-1]])
        start = float(np.sum(steps[:shift]))
    target = start - delay + np.arange(n_samples) * sample_dt
    return np.stack([np.interp(target, source, plan[:, c]) for c in range(plan.shape[1])],
                    axis=-1)
