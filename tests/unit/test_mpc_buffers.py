"""HyperMPC's inputs: the history buffer is aligned exactly as the training windows."""

import numpy as np
import pytest
from conftest import assert_close

from hypermpc.data import Episode, make_windows
from hypermpc.mpc import HistoryBuffer, planned_controls


def test_history_buffer_matches_training_windows_step_by_step():
    rng = np.random.default_rng(0)
    n, history, horizon = 60, 7, 10
    states, controls = rng.normal(size=(n, 2)), rng.normal(size=(n, 1))
    episode = Episode("e", np.arange(n) * 0.01, states, controls)
    windows = make_windows([episode], history, horizon, stride=1)
    buffer = HistoryBuffer(history, states[0], nu=1)
    seen = 0
    for i in range(n - horizon + 1):
        # control step i: the current state is states[i]; the buffer holds i-T_o … i-1
        if i >= history:
            k = int(np.flatnonzero(windows.start == i)[0])
            assert_close(buffer.states, windows.history_states[k], rtol=0)
            assert_close(buffer.controls, windows.history_controls[k], rtol=0)
            assert_close(windows.states[k, 0], states[i], rtol=0)
            seen += 1
        buffer.push(states[i], controls[i])  # u_i applied from x_i
    assert seen == len(windows)


def test_history_buffer_prefill_and_shape_check():
    buffer = HistoryBuffer(3, [1.0, 2.0], nu=1)
    assert_close(buffer.states, [[1, 2]] * 3)
    assert_close(buffer.controls, np.zeros((3, 1)))
    try:
        buffer.push([1.0], [0.0])
    except ValueError as exc:
        assert "state of shape" in str(exc)
    else:
        raise AssertionError("a wrong state shape must be rejected")


def test_history_buffer_rejects_non_finite_values_naming_the_argument():
    buffer = HistoryBuffer(3, [1.0, 2.0], nu=1)
    with pytest.raises(ValueError, match=r"^state contains NaN or inf: \[nan, 0\.0\]"):
        buffer.push([np.nan, 0.0], [0.5])
    with pytest.raises(ValueError, match=r"^control contains NaN or inf: \[inf\]"):
        buffer.push([0.0, 0.0], [np.inf])
    assert_close(buffer.states, [[1, 2]] * 3, rtol=0)  # nothing was recorded
    assert_close(buffer.controls, np.zeros((3, 1)), rtol=0)
    with pytest.raises(ValueError, match="initial_state contains NaN"):
        HistoryBuffer(3, [np.nan, 0.0], nu=1)


def test_planned_controls_shift_resample_and_hold():
    plan = np.arange(6.0)[:, None]  # value k at time k·0.02
    out = planned_controls(plan, plan_dt=0.02, n_samples=12, sample_dt=0.01, shift=1)
    # t_j = 0.02 + 0.01 j on the previous plan: values 1, 1.5, 2, ... held at 5 past the end
    assert_close(out[:9, 0], 1.0 + 0.5 * np.arange(9))
    assert_close(out[9:, 0], 5.0)
    same_grid = planned_controls(plan, 0.01, 4, 0.01, shift=1)
    assert_close(same_grid[:, 0], [1, 2, 3, 4])  # equal grids: just the shifted plan


def test_planned_controls_of_a_delayed_plan_start_that_much_earlier():
    # each plan starts `delay` after its measurement: the horizon that starts at the new
    # measurement lies `delay` before the previous plan's node 1
    plan = np.arange(6.0)[:, None]  # value k at time k·0.03 after the previous plan's node 0
    out = planned_controls(plan, plan_dt=0.03, n_samples=4, sample_dt=0.01, shift=1,
                           delay=0.02)
    assert_close(out[:, 0], (0.01 + 0.01 * np.arange(4)) / 0.03)
    none = planned_controls(plan, 0.03, 4, 0.01, shift=1)
    assert_close(out[:, 0], none[:, 0] - 0.02 / 0.03)
