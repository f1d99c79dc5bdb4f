"""The anticipation scores: R², correlation and RMSE of a predicted parameter trajectory
against the truth over the horizon."""

import numpy as np
import pytest
from conftest import assert_close

from hypermpc.evaluation.anticipation import held_constant, horizon_fit


def _swing(windows=40, horizon=25, seed=0):
    """Two components of a sine of random phase per window: a truth that varies along the
    horizon and between windows."""
    rng = np.random.default_rng(seed)
    t = np.arange(horizon) * 0.04
    phase = rng.uniform(0, 2 * np.pi, size=(windows, 1, 1))
    return 10 * np.sin(2 * np.pi * t[None, :, None] / 2.0 + phase + np.array([0.0, 1.0]))


def test_the_truth_scores_one_and_its_mean_scores_zero():
    truth = _swing()
    perfect = horizon_fit(truth, truth)
    assert perfect["r2"] == 1.0 and perfect["rmse"] == 0.0 and perfect["windows"] == 40
    assert_close(perfect["corr"], 1.0)
    assert_close(perfect["r2_by_step"], np.ones(25))
    mean = np.broadcast_to(truth.mean(axis=(0, 1)), truth.shape)
    assert abs(horizon_fit(mean, truth)["r2"]) < 1e-12


def test_a_scaled_prediction_keeps_its_correlation_but_loses_r2():
    truth = _swing()
    half = horizon_fit(0.5 * truth, truth)
    assert_close(half["corr"], 1.0)
    # SSE = 0.25 Σ t², SST = Σ (t − t̄)²: R² ≈ 0.75 for a zero-mean truth
    expected = 1 - 0.25 * np.sum(truth ** 2) / np.sum((truth - truth.mean(axis=(0, 1))) ** 2)
    assert_close(half["r2"], expected)
    assert horizon_fit(-truth, truth)["corr"] < -0.99


def test_holding_the_first_step_loses_r2_along_the_horizon():
    truth = _swing()
    held = horizon_fit(held_constant(truth), truth)
    steps = held["r2_by_step"]
    assert_close(steps[0], 1.0) and steps[-1] < 0.5 and held["r2"] < 1.0
    constant = np.repeat(truth[:, :1], 25, axis=1)  # a truth that does not change is held
    assert horizon_fit(held_constant(constant), constant)["r2"] == 1.0


def test_windows_with_an_unknown_truth_are_left_out():
    truth = _swing()
    predicted = truth + 1.0
    truth_nan = truth.copy()
    truth_nan[3, 5, 0] = np.nan
    fit = horizon_fit(predicted, truth_nan)
    assert fit["windows"] == 39
    assert fit == horizon_fit(np.delete(predicted, 3, 0), np.delete(truth, 3, 0))
    assert horizon_fit(predicted, np.full_like(truth, np.nan))["r2"] is None


def test_shapes_must_agree():
    with pytest.raises(ValueError, match="must both be"):
        horizon_fit(np.zeros((2, 3, 1)), np.zeros((2, 4, 1)))
