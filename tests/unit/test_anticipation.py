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


def test_the_section_scores_each_predictor_also_against_its_own_models_need():
    from types import SimpleNamespace

    from hypermpc.experiment import Anticipation, anticipation_section
    from hypermpc.models import QUADROTOR

    swing = _swing(windows=30, horizon=20)
    windows = SimpleNamespace(states=np.zeros((30, 20, QUADROTOR.nx)))

    def as_theta(force):
        out = np.full(force.shape[:2] + (QUADROTOR.n_params,), np.nan)
        out[..., 7:9] = force
        return out

    def model_truth(w, dt, theta_const):  # the model's need shifts with its θ_const
        return as_theta(swing + theta_const[7])

    section = anticipation_section(Anticipation(
        truth=lambda w, dt: as_theta(-swing), groups=(("horizontal", ("fx", "fy")),),
        model_truth=model_truth))
    theta_const = np.zeros(QUADROTOR.n_params)
    theta_const[7] = 2.0
    predicted = np.repeat(as_theta(swing + 2.0), 2, axis=1)[:, :39]  # θ at half steps
    predicted[..., :7] = predicted[..., 9] = 0.0
    ctx = SimpleNamespace(system=SimpleNamespace(model=QUADROTOR),
                          dataset=SimpleNamespace(schema=SimpleNamespace(sample_time=0.04)),
                          evaluations={"hyperpm": {
                              "windows": windows, "theta_half": predicted,
                              "predictor": SimpleNamespace(theta_const=theta_const)}})
    rows = section.compute(ctx)
    assert rows["hyperpm"]["r2_horizontal_model"] == 1.0  # exactly its model's need
    assert rows["hyperpm"]["r2_horizontal"] < -1  # the opposite of the simulator's truth
    held = rows["truth_held"]
    assert held["r2_horizontal_by_step"][0] == held["r2_horizontal_model_by_step"][0] == 1.0
    table = "\n".join(section.render(rows, {}))
    assert "R² horizontal, the model's need" in table and "| `hyperpm` |" in table


def test_the_drone_models_need_recovers_a_constant_force_the_model_flies_under():
    """A flight of the nominal model itself under constant frame forces: the force it needs
    beyond its own acceleration (model_needed, forces set aside) is those forces."""
    from types import SimpleNamespace

    import jax
    import jax.numpy as jnp

    from hypermpc.integrate import rollout
    from hypermpc.models import QUADROTOR
    from hypermpc.systems.drone.report import FORCES, model_needed

    dt, steps = 0.01, 120
    theta = np.array(QUADROTOR.nominal, dtype=float)
    force = np.array([1.5, -0.8, 0.4])
    theta[list(FORCES)] = force
    x0 = np.zeros(QUADROTOR.nx)
    x0[3] = 1.0  # level, at rest
    t = np.arange(steps)[:, None] * dt
    hover = 9.81 * theta[0] / 4 / theta[QUADROTOR.parameter_index("Ct")]
    controls = hover * (1.0 + 0.05 * np.sin(2 * np.pi * t + np.arange(4)))  # smooth thrusts
    states = np.asarray(rollout(jax.jit(QUADROTOR.f_jax), jnp.asarray(x0, jnp.float32),
                                jnp.asarray(controls, jnp.float32),
                                jnp.asarray(theta, jnp.float32), dt, n_steps=steps))[:-1]
    windows = SimpleNamespace(states=states[None], controls=controls[None].astype(np.float32))
    need = model_needed(windows, dt, theta)
    assert need.shape == (1, steps, QUADROTOR.n_params)
    inner = need[0, 10:-10][:, list(FORCES)]  # away from the averaging's and gradient's ends
    np.testing.assert_allclose(inner, np.broadcast_to(force, inner.shape), atol=0.05)
    assert np.isnan(need[0, :, 0]).all()  # only the forces are scored
