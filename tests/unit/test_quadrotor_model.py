"""The quadrotor model (one definition for JAX and CasADi) and the predictors on it: additive
forces, parameters fitted but not varied, HyperPM on top of a trained residual model."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close
from scipy.spatial.transform import Rotation

from hypermpc.models import QUADROTOR
from hypermpc.models.quadrotor import GRAVITY, PITCH_ARM, ROLL_ARM
from hypermpc.models.residual import ResidualSpec, residual_model
from hypermpc.predictors import (
    HistoryNormaliser,
    HyperDynamicsConfig,
    HyperPMConfig,
    ObserverConfig,
    PredictorSpec,
    ResidualConfig,
    build_predictor,
    trainable_filter,
)

HOVER = np.array([0, 0, 2.0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0])


def _state(rng):
    x = rng.normal(size=13)
    x[3:7] *= 0.7  # not unit on purpose: the model normalises
    return x


@pytest.mark.parametrize("model", [
    QUADROTOR,
    residual_model(QUADROTOR, QUADROTOR.nominal,
                   ResidualSpec(hidden=(8,), outputs=(7, 8, 9), inputs=tuple(range(3, 13)),
                                use_controls=False, state_scale=(1.0,) * 13,
                                control_scale=(1.0,) * 4, init_scale=1.0))],
    ids=["quadrotor", "quadrotor_residual"])
def test_jax_and_casadi_agree_in_float64(model, rng):
    f_ca = model.casadi_function()
    for _ in range(30):
        x, u = _state(rng), rng.uniform(0, 13, size=4)
        theta = model.nominal.copy()
        theta[1:7] *= rng.uniform(0.5, 2.0, size=6)
        theta[7:10] = rng.normal(size=3)
        jax_val = np.asarray(model.f_jax(jnp.asarray(x), jnp.asarray(u), jnp.asarray(theta)))
        assert_close(jax_val, np.asarray(f_ca(x, u, theta)).ravel(), rtol=1e-10, atol=1e-10)


def test_hover_thrust_holds_the_vehicle_and_the_payload():
    theta = QUADROTOR.nominal
    u = np.full(4, theta[0] * GRAVITY / 4)
    assert_close(QUADROTOR.f_jax(HOVER, u, theta), np.zeros(13), atol=1e-12)
    # an added upward force of the payload's weight is the same as a lighter vehicle
    theta_oracle = theta.copy()
    theta_oracle[0], theta_oracle[9] = 1.325, -0.5 * GRAVITY
    u = np.full(4, 1.825 * GRAVITY / 4)
    assert_close(QUADROTOR.f_jax(HOVER, u, theta_oracle)[7:10], np.zeros(3), atol=1e-12)


def test_thrust_acts_along_the_rotated_body_axis_and_moments_follow_the_rotor_layout(rng):
    theta = QUADROTOR.nominal.copy()
    theta[1] = 0.0 + 1e-9  # no drag
    for _ in range(10):
        rot = Rotation.random(random_state=rng.integers(1 << 30))
        qx, qy, qz, qw = rot.as_quat()
        x = HOVER.copy()
        x[3:7] = np.array([qw, qx, qy, qz]) * 1.7  # any norm
        u = rng.uniform(0, 13, size=4)
        acc = np.asarray(QUADROTOR.f_jax(x, u, theta))[7:10]
        expected = rot.apply([0, 0, u.sum() / theta[0]]) - [0, 0, GRAVITY]
        assert_close(acc, expected, rtol=1e-10, atol=1e-12)
    # at rest, ω̇ = M / J with M from the rotor positions (x, y) and the yaw signs
    positions = np.array([[-PITCH_ARM, -ROLL_ARM], [-PITCH_ARM, ROLL_ARM],
                          [PITCH_ARM, ROLL_ARM], [PITCH_ARM, -ROLL_ARM]])
    u = np.array([1.0, 2.0, 3.0, 4.5])
    mx = np.sum(positions[:, 1] * u)  # r × (0, 0, u): (r_y u, −r_x u, 0)
    my = np.sum(-positions[:, 0] * u)
    mz = theta[2] * np.dot([1, -1, 1, -1], u)
    wdot = np.asarray(QUADROTOR.f_jax(HOVER, u, theta))[10:]
    assert_close(wdot, np.array([mx, my, mz]) / theta[4:7], rtol=1e-10)


def test_quaternion_derivative_is_half_q_times_omega(rng):
    x = HOVER.copy()
    x[3:7] = Rotation.random(random_state=3).as_quat()[[3, 0, 1, 2]]
    x[10:] = rng.normal(size=3)
    qdot = np.asarray(QUADROTOR.f_jax(x, np.zeros(4), QUADROTOR.nominal))[3:7]
    w, v = x[3], x[4:7]
    omega = x[10:]
    expected = 0.5 * np.concatenate([[-v @ omega], w * omega + np.cross(v, omega)])
    assert_close(qdot, expected, rtol=1e-12)


def _normaliser(model):
    return HistoryNormaliser.fit(model, np.ones((4, 25, model.nx)), np.ones((4, 25, model.nu)))


def test_hyperpm_varies_only_the_forces_additively_within_delta_max():
    spec = PredictorSpec("hyperpm", "long", 16, n_reg=0.1, architecture=HyperPMConfig(
        n_control_points=4, gru_size=4, features=4, hidden2=8, delta_max=3.0,
        last_point_on_const=True))
    theta0 = QUADROTOR.nominal.copy()
    theta0[7:10] = [0.5, -0.2, -4.9]
    predictor = build_predictor(spec, QUADROTOR, _normaliser(QUADROTOR), horizon=20,
                                theta_init=theta0, key=jax.random.PRNGKey(0),
                                dtype=jnp.float64)
    # push the output layer far from zero so the deviations are large
    predictor = jax.tree_util.tree_map(lambda a: a * 3e3 if a.dtype == jnp.float64 and
                                       a.ndim == 2 and a.shape[0] == 4 * 3 else a, predictor)
    rng = np.random.default_rng(0)
    points, deviation = predictor(rng.normal(size=(25, 13)), rng.uniform(0, 13, (25, 4)),
                                  rng.uniform(0, 13, (20, 4)))
    assert points.shape == (4, 10) and deviation.shape == (4, 3)
    const = np.asarray(predictor.theta_const)  # theta0 (stored in float32)
    assert_close(const, theta0, rtol=1e-6, atol=1e-7)
    assert_close(points[:, :7], np.tile(const[:7], (4, 1)), rtol=0)  # not varied
    forces = np.asarray(points[:, 7:]) - const[7:]
    assert_close(forces, deviation, rtol=1e-12, atol=1e-12)  # additive, in newtons
    assert np.all(np.abs(forces) <= 3.0 + 1e-9) and np.abs(forces[:-1]).max() > 0.1
    assert_close(forces[-1], np.zeros(3), atol=0)  # last point on θ_const


def test_hyperdynamics_predicts_only_the_varying_parameters():
    spec = PredictorSpec("hd_l", "long", 16, architecture=HyperDynamicsConfig(4, 8))
    predictor = build_predictor(spec, QUADROTOR, _normaliser(QUADROTOR), horizon=20,
                                key=jax.random.PRNGKey(1), dtype=jnp.float64)
    assert predictor.layers[-1].weight.shape == (3, 8)
    theta, _ = predictor(np.ones((25, 13)), np.ones((25, 4)), np.ones((20, 4)))
    assert_close(theta[0, :7], predictor.theta_const[:7], rtol=0)  # only the forces move


def test_hyperpm_on_a_trained_residual_keeps_its_network_and_predicts_forces():
    res = ResidualConfig(hidden=(8,), outputs=(7, 8, 9), inputs=tuple(range(3, 13)),
                         use_controls=False)
    normaliser = _normaliser(QUADROTOR)
    trained = build_predictor(PredictorSpec("res", "long", 16, architecture=res), QUADROTOR,
                              normaliser, horizon=20, key=jax.random.PRNGKey(2),
                              dtype=jnp.float64)
    full = np.asarray(trained.theta_const) * 1.01  # "trained" network weights
    spec = PredictorSpec("hyperpm_res", "long", 16, init_from="res", residual=res,
                         architecture=HyperPMConfig(n_control_points=4, gru_size=4,
                                                    features=4, hidden2=8, delta_max=1.0))
    hyper = build_predictor(spec, QUADROTOR, normaliser, horizon=20, theta_init=full,
                            key=jax.random.PRNGKey(3), dtype=jnp.float64)
    assert hyper.model.n_params == full.size
    varying = [hyper.model.parameter_names[i] for i in hyper.model.varying_indices]
    assert varying == ["fx", "fy", "fz"]
    assert not hyper.model.learnable_mask[QUADROTOR.n_params:].any()  # the network is frozen
    points, _ = hyper(np.ones((25, 13)), np.ones((25, 4)), np.ones((20, 4)))
    assert_close(points[0, QUADROTOR.n_params:], full[QUADROTOR.n_params:], rtol=1e-6)
    assert PredictorSpec.from_dict(spec.to_dict()) == spec  # stored in config.json
    with pytest.raises(ValueError, match="trained 'res' run"):
        build_predictor(spec, QUADROTOR, normaliser, horizon=20, key=jax.random.PRNGKey(3))


def test_history_features_leave_the_position_out():
    normaliser = _normaliser(QUADROTOR)
    assert normaliser.n_features == 10 + 4
    states = np.zeros((5, 13))
    states[:, :3] = 1e3  # a far-away position changes nothing the networks see
    a = normaliser(jnp.asarray(states), jnp.ones((5, 4)))
    b = normaliser(jnp.zeros((5, 13)), jnp.ones((5, 4)))
    assert_close(a, b, rtol=0)


def _flight(theta, steps=25, dt=0.01, seed=3):
    """RK4 at ``dt`` with 10 substeps from a tilted, moving state under varying thrusts."""
    rng = np.random.default_rng(seed)
    f = jax.jit(lambda x, u: QUADROTOR.f_jax(x, u, jnp.asarray(theta)))
    x = np.zeros(13)
    x[2], x[3:7], x[7:10] = 3.0, np.array([0.99, 0.05, -0.08, 0.02]), [0.5, -0.3, 0.2]
    x[3:7] /= np.linalg.norm(x[3:7])
    states, controls, h = [], [], dt / 10
    for _ in range(steps):
        u = 4.5 + rng.uniform(-0.5, 0.5, 4)
        states.append(x.copy())
        controls.append(u)
        for _ in range(10):
            k1 = np.asarray(f(x, u))
            k2 = np.asarray(f(x + h / 2 * k1, u))
            k3 = np.asarray(f(x + h / 2 * k2, u))
            k4 = np.asarray(f(x + h * k3, u))
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(states), np.array(controls)


def test_the_observer_recovers_a_constant_frame_force_from_the_history():
    truth = QUADROTOR.nominal.copy()
    truth[7:10] = [2.0, -1.5, -3.0]  # the force the model is told nothing about
    states, controls = _flight(truth)
    spec = PredictorSpec("dob", "long", 16, architecture=ObserverConfig(samples=5))
    observer = build_predictor(spec, QUADROTOR, _normaliser(QUADROTOR), horizon=20,
                               key=jax.random.PRNGKey(0), dtype=jnp.float64, sample_time=0.01)
    assert not jax.tree_util.tree_leaves(eqx.filter(observer, trainable_filter(observer)))
    theta, deviation = observer(states, controls, np.zeros((20, 4)))
    assert theta.shape == (1, QUADROTOR.n_params) and not np.any(deviation)
    assert_close(theta[0, :7], QUADROTOR.nominal[:7], rtol=1e-6)  # only the forces move
    # finite differences of the last samples: a newton's error is a few % of the force
    assert_close(theta[0, 7:], truth[7:], atol=0.05)
    with pytest.raises(ValueError, match="sample_time"):
        build_predictor(spec, QUADROTOR, _normaliser(QUADROTOR), horizon=20,
                        key=jax.random.PRNGKey(0))


def test_the_observer_keeps_the_dtype_of_its_parameters():
    states, controls = _flight(QUADROTOR.nominal)
    spec = PredictorSpec("dob", "long", 16, architecture=ObserverConfig(samples=3))
    observer = build_predictor(spec, QUADROTOR, _normaliser(QUADROTOR), horizon=20,
                               key=jax.random.PRNGKey(0), sample_time=0.01)  # float32
    theta, _ = observer(jnp.asarray(states, jnp.float32), jnp.asarray(controls, jnp.float32),
                        jnp.zeros((20, 4), jnp.float32))
    assert theta.dtype == jnp.float32  # under x64 too: a scan carries it in training


def test_hyperpm_on_the_observer_moves_the_forces_away_from_the_present_estimate():
    truth = QUADROTOR.nominal.copy()
    truth[7:10] = [2.0, -1.5, -3.0]
    states, controls = _flight(truth)
    arch = HyperPMConfig(n_control_points=4, gru_size=4, features=4, hidden2=8, delta_max=3.0,
                         observer=ObserverConfig(samples=5))
    spec = PredictorSpec("hyperpm_dob", "long", 16, architecture=arch)
    assert PredictorSpec.from_dict(spec.to_dict()) == spec  # config.json round trip
    predictor = build_predictor(spec, QUADROTOR, _normaliser(QUADROTOR), horizon=20,
                                key=jax.random.PRNGKey(0), dtype=jnp.float64, sample_time=0.01)
    observer = build_predictor(PredictorSpec("dob", "long", 16, architecture=arch.observer),
                               QUADROTOR, _normaliser(QUADROTOR), horizon=20,
                               key=jax.random.PRNGKey(0), dtype=jnp.float64, sample_time=0.01)
    points, deviation = predictor(states, controls, controls[:20])
    present = np.asarray(observer(states, controls, controls[:20])[0][0, 7:])
    assert_close(points[:, 7:] - present, deviation, rtol=1e-9, atol=1e-9)
    assert_close(points[-1, 7:], present, rtol=1e-9, atol=1e-12)  # the last point stays there
    assert_close(points[:, :7], np.tile(predictor.theta_const[:7], (4, 1)), rtol=0)


def test_history_rates_are_the_increments_scaled_by_their_rms_and_survive_the_config():
    from hypermpc.training.run_config import NormaliserConfig

    rng = np.random.default_rng(3)
    states = rng.normal(size=(6, 25, QUADROTOR.nx)) * 5.0
    controls = rng.uniform(0, 13, (6, 25, QUADROTOR.nu))
    plain = _normaliser(QUADROTOR)
    norm = HistoryNormaliser.fit(QUADROTOR, states, controls, rates=True)
    chosen = [i for i, v in enumerate(QUADROTOR.states) if v.feature and not v.angle]
    assert norm.rate_index == tuple(chosen) and len(chosen) == 10  # quaternion, v, ω
    steps = np.diff(states[..., chosen], axis=-2)
    rms = np.sqrt(np.mean(steps.reshape(-1, len(chosen)) ** 2, axis=0))
    assert_close(norm.rate_scale.value, rms, rtol=1e-5)
    features = np.asarray(norm(states[0], controls[0]))
    assert features.shape == (25, norm.n_features) == (25, plain.n_features + len(chosen))
    base = plain.n_features - QUADROTOR.nu  # the scaled states, then the rates, then controls
    assert_close(features[0, base:base + len(chosen)], np.zeros(len(chosen)), atol=0)
    assert_close(features[1:, base:base + len(chosen)], steps[0] / rms, rtol=1e-5, atol=1e-6)
    # without rates the features are the plain ones, and the config rebuilds either exactly
    assert_close(np.asarray(HistoryNormaliser.fit(QUADROTOR, states, controls)(
        states[0], controls[0])), np.delete(features, np.s_[base:base + len(chosen)], axis=1),
        rtol=1e-6)
    rebuilt = NormaliserConfig.of(norm).build()
    assert_close(np.asarray(rebuilt(states[0], controls[0])), features, rtol=0)
    assert NormaliserConfig.of(plain).build().rate_scale is None
