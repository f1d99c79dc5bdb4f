"""``reproduce f1tenth``: the load-transfer maths, the σ_robust ablation specs, the CLI."""


import numpy as np
import pytest
from click.testing import CliRunner

from hypermpc.cli import main
from hypermpc.data import DataError
from hypermpc.experiment import reproduce
from hypermpc.models.car import GRAVITY, MASS, WHEELBASE, front_normal_force
from hypermpc.predictors import HistoryNormaliser, HyperPMPredictor, PredictorSpec, build_predictor
from hypermpc.systems.f1tenth import system as repro
from hypermpc.systems.f1tenth.load_transfer import (
    fit_cg_height,
    longitudinal_acceleration,
    pearson,
    physical_front_normal_force,
    series_by_absolute_time,
)
from hypermpc.systems.f1tenth.system import F1TENTH_SYSTEM, SIGMA_ABLATION

DT = 0.01


def _drive(n=1500, seed=0):
    """Smooth synthetic body velocities of a car (v_x, v_y, r) and their exact a_x."""
    t = np.arange(n) * DT
    w = 2 * np.pi * 0.8
    v_x = 2.0 + 0.5 * np.sin(w * t)
    v_y = 0.3 * np.cos(1.3 * w * t)
    r = 0.6 * np.sin(0.7 * w * t + 0.3)
    a_x = 0.5 * w * np.cos(w * t) - r * v_y
    return t, v_x, v_y, r, a_x


def test_longitudinal_acceleration_is_exact_for_cubic_signals():
    # Savitzky–Golay of order 3 reproduces cubics and their derivative, ends included
    t = np.arange(400) * DT
    v_x = 1.0 + 0.5 * t - 0.2 * t**2 + 0.03 * t**3
    v_y, r = 0.1 + 0.05 * t - 0.01 * t**3, 0.3 - 0.1 * t + 0.02 * t**2
    a_x = 0.5 - 0.4 * t + 0.09 * t**2 - r * v_y
    np.testing.assert_allclose(longitudinal_acceleration(v_x, v_y, r, DT), a_x, atol=1e-9)


def test_longitudinal_acceleration_matches_the_analytic_derivative():
    _, v_x, v_y, r, a_x = _drive()
    est = longitudinal_acceleration(v_x, v_y, r, DT)
    # the 0.41 s filter passes > 99 % of the 0.8 Hz signal (max |a_x| ≈ 2.6 m/s²)
    np.testing.assert_allclose(est[20:-20], a_x[20:-20], atol=1e-2)
    np.testing.assert_allclose(est, a_x, atol=0.2)  # end handling: a cubic fit to 21 samples
    # the frame-rotation term matters: without −r v_y the error is of its size
    assert np.max(np.abs(est - (a_x + r * v_y))) > 0.1


def test_longitudinal_acceleration_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        longitudinal_acceleration(np.ones(10), np.ones(9), np.ones(10), DT)
    with pytest.raises(ValueError, match="too short"):
        longitudinal_acceleration(np.ones(3), np.ones(3), np.ones(3), DT)


def test_fit_cg_height_recovers_a_known_height_from_noisy_logs():
    rng = np.random.default_rng(1)
    _, v_x, v_y, r, a_x = _drive()
    h_true, l_r = 0.045, 0.15
    f_zf = physical_front_normal_force(l_r, a_x, h_true) + rng.normal(0, 0.05, a_x.shape)
    measured = longitudinal_acceleration(v_x + rng.normal(0, 0.002, v_x.shape), v_y, r, DT)
    fit = fit_cg_height(f_zf, measured, l_r)
    assert fit.h_cg == pytest.approx(h_true, rel=0.02)
    assert fit.h_cg_free == pytest.approx(h_true, rel=0.02)
    assert fit.l_r_static_free == pytest.approx(l_r, abs=1e-3)
    assert fit.n_samples == a_x.size and fit.rms_residual < 0.1


def test_fit_cg_height_with_an_offset_static_load():
    # a predicted l_r offset against l_r,const is absorbed by the two-parameter fit only
    _, _, _, _, a_x = _drive()
    f_zf = physical_front_normal_force(0.16, a_x, 0.03)
    fit = fit_cg_height(f_zf, a_x, 0.15)
    assert fit.h_cg_free == pytest.approx(0.03, rel=1e-9)
    assert fit.l_r_static_free == pytest.approx(0.16, rel=1e-9)


def test_physical_force_is_the_static_force_without_acceleration():
    assert physical_front_normal_force(0.12, 0.0, 0.05) == pytest.approx(
        front_normal_force(0.12))
    # braking (a_x < 0) loads the front axle by m h |a_x| / L
    assert physical_front_normal_force(0.12, -2.0, 0.05) - front_normal_force(0.12) == \
        pytest.approx(MASS * 0.05 * 2.0 / WHEELBASE)
    assert front_normal_force(WHEELBASE) == pytest.approx(MASS * GRAVITY)


def test_fit_cg_height_rejects_bad_input():
    with pytest.raises(ValueError, match="constant"):
        fit_cg_height(np.ones(10), np.zeros(10), 0.15)
    with pytest.raises(ValueError, match="shape"):
        fit_cg_height(np.ones(10), np.zeros(9), 0.15)
    with pytest.raises(ValueError, match="finite"):
        fit_cg_height(np.array([1.0, np.nan, 2.0]), np.array([0.0, 1.0, 2.0]), 0.15)


def test_series_by_absolute_time_freshest_and_averaged():
    starts = np.array([10, 15, 20])
    # value = 100·window + lead, so each entry says where it came from
    values = 100.0 * np.arange(3)[:, None] + np.arange(8)[None, :]
    samples, fresh = series_by_absolute_time(values, starts, max_lead=5)
    np.testing.assert_array_equal(samples, np.arange(10, 25))
    np.testing.assert_array_equal(fresh, np.concatenate([np.arange(5), 100 + np.arange(5),
                                                         200 + np.arange(5)]))
    samples, mean = series_by_absolute_time(values, starts)
    np.testing.assert_array_equal(samples, np.arange(10, 28))
    assert mean[samples.tolist().index(17)] == pytest.approx((7 + 102) / 2)  # two windows
    assert mean[samples.tolist().index(22)] == pytest.approx((107 + 202) / 2)


def test_pearson_sign_and_degenerate_input():
    x = np.linspace(0, 1, 50)
    assert pearson(x, 3 * x + 1) == pytest.approx(1.0)
    assert pearson(x, -x) == pytest.approx(-1.0)
    assert np.isnan(pearson(x, np.ones_like(x)))


def test_deterioration_reproduces_the_papers_eac_table():
    assert repro.deterioration_pct(0.0147, 0.0123) == pytest.approx(16.32, abs=0.01)
    assert repro.deterioration_pct(0.0137, 0.0123) == pytest.approx(10.22, abs=0.01)
    assert repro.deterioration_pct(0.475, 0.447) == pytest.approx(5.89, abs=0.01)


def test_illustration_windows_are_chosen_from_the_logs_only():
    rng = np.random.default_rng(0)
    a_x = rng.normal(size=(12, 85)) * 0.1
    episodes = np.repeat([0, 1, 2], 4)
    a_x[5] *= 30  # run 1's most dynamic window
    a_x[9] *= 20  # run 2's
    a_x[2] *= 10  # run 0's
    assert repro.select_illustration_windows(a_x, episodes) == [2, 5, 9]
    assert repro.select_illustration_windows(a_x, episodes, count=2) == [5, 9]


@pytest.mark.parametrize("preset", ["quick", "paper", "tiny"])
def test_sigma_ablation_runs_differ_from_hyperpm_only_in_sigma(preset):
    p = F1TENTH_SYSTEM.preset(preset)
    base = p.spec("hyperpm")
    assert base.architecture.sigma_robust == 0.5 and SIGMA_ABLATION[0.5] == "hyperpm"
    for sigma in (0.05, 0.2):
        spec = p.spec(SIGMA_ABLATION[sigma])
        assert spec.architecture.sigma_robust == sigma
        assert spec.architecture == type(base.architecture)(
            **{**vars(base.architecture), "sigma_robust": sigma})
        assert (spec.mode, spec.batch_size, spec.n_reg, spec.init_from) == (
            base.mode, base.batch_size, base.n_reg, base.init_from)
        assert p.train_config(spec.name) == p.train_config("hyperpm")  # same schedule
        assert PredictorSpec.from_dict(spec.to_dict()) == spec  # the checkpoint round trip


def test_an_ablation_name_builds_the_architecture_not_the_name():
    import jax

    spec = F1TENTH_SYSTEM.preset("tiny").spec("hyperpm_sigma0.05")
    model = F1TENTH_SYSTEM.model
    normaliser = HistoryNormaliser.fit(model, np.ones((4, 50, 3)), np.ones((4, 50, 2)))
    predictor = build_predictor(spec, model, normaliser, horizon=85,
                                key=jax.random.PRNGKey(0))
    assert isinstance(predictor, HyperPMPredictor) and predictor.sigma_robust == 0.05


def test_missing_data_file_is_a_clear_error(tmp_path):
    missing = tmp_path / "no_such_log.csv"
    result = CliRunner().invoke(main, ["reproduce", "f1tenth", "--preset", "tiny", "--out",
                                       str(tmp_path / "out"), "--data", str(missing)])
    assert result.exit_code == 2
    assert "--data" in result.output and "no_such_log.csv" in result.output
    with pytest.raises(DataError, match=r"--data .*no_such_log\.csv: no such file"):
        reproduce(F1TENTH_SYSTEM, "tiny", tmp_path / "out", data_path=missing)
    from dataclasses import replace

    no_default = replace(F1TENTH_SYSTEM, data=replace(F1TENTH_SYSTEM.data,
                                                      default_path=lambda: None))
    with pytest.raises(DataError, match="pass --data"):
        reproduce(no_default, "tiny", tmp_path / "out2")

