"""Predictors: causality of the masked layers, training-only noise, initialisation, bounds."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close
from hypothesis import given, settings
from hypothesis import strategies as st

from hypermpc.models import PENDULUM
from hypermpc.predictors import (
    HistoryNormaliser,
    HyperDynamicsConfig,
    HyperPMConfig,
    PredictorSpec,
    ResidualConfig,
    build_predictor,
    causal_block_mask,
)

H, T_O = 60, 12
NORM = HistoryNormaliser.fit(PENDULUM, np.array([[0.0, 15.0]]), np.array([[1.0]]))
THETA0 = np.array([0.8, 0.6, 0.1, 0.01, 1.0])


def _hyperpm(key=0, n=10, band=3, delta_max=0.75, eac=False, scale_weights=1.0):
    cfg = HyperPMConfig(n_control_points=n, gru_size=4, features=6, hidden2=16,
                        delta_max=delta_max, sigma_robust=0.2, band=band,
                        use_planned_controls=not eac)
    model = build_predictor(PredictorSpec("hyperpm", "long", 8, 0.05, cfg), PENDULUM, NORM,
                            horizon=H, theta_init=THETA0, key=jax.random.PRNGKey(key),
                            dtype=jnp.float64)
    if scale_weights != 1.0:  # large random weights so the outputs are far from θ_const
        leaves, tree = jax.tree_util.tree_flatten(eqx.filter(model, eqx.is_inexact_array))
        keys = jax.random.split(jax.random.PRNGKey(key + 1), len(leaves))
        leaves = [scale_weights * jax.random.normal(k, leaf.shape)
                  for k, leaf in zip(keys, leaves, strict=True)]
        new = jax.tree_util.tree_unflatten(tree, leaves)
        model = eqx.combine(new, eqx.filter(model, eqx.is_inexact_array, inverse=True))
        # keep the frozen parts (masks, fit operator, scales) as built
        model = eqx.tree_at(lambda m: (m.causal1.mask, m.causal2.mask, m.fit, m.normaliser),
                            model, (_hyperpm(key, n, band).causal1.mask,
                                    _hyperpm(key, n, band).causal2.mask,
                                    _hyperpm(key, n, band).fit,
                                    _hyperpm(key, n, band).normaliser))
    return model


def _inputs(seed):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.normal(size=(T_O, 2))), jnp.asarray(rng.uniform(-1, 1, (T_O, 1))),
            jnp.asarray(rng.uniform(-1, 1, (H, 1))))


def test_causal_mask_structure():
    mask = causal_block_mask(4, 2, 3, band=2)
    blocks = mask[::3, ::2].astype(int)
    assert blocks.tolist() == [[1, 0, 0, 0], [1, 1, 0, 0], [0, 1, 1, 0], [0, 0, 1, 1]]
    assert causal_block_mask(3, 1, 1, band=-1).astype(int).tolist() == [[1, 0, 0], [1, 1, 0],
                                                                           [1, 1, 1]]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), i=st.integers(0, 8), band=st.sampled_from([-1, 2, 3]))
def test_parameters_at_point_i_ignore_planned_controls_after_i(seed, i, band):
    model = _hyperpm(key=seed % 97, band=band, scale_weights=0.7)
    hs, hc, _ = _inputs(seed)
    rng = np.random.default_rng(seed + 1)
    points_a = jnp.asarray(rng.normal(size=(10, 1)))
    points_b = points_a.at[i + 1:].set(jnp.asarray(rng.normal(size=(10 - i - 1, 1)) * 5))

    def deltas(points):
        # feed control points directly through the network's causal path
        fake = model.fit.value  # [n, H]; pick planned controls whose fit equals `points`
        controls = jnp.linalg.lstsq(fake, points)[0] * model.normaliser.control_scale.value
        return model.deltas(hs, hc, controls)

    da, db = deltas(points_a), deltas(points_b)
    assert_close(da[: i + 1], db[: i + 1], rtol=1e-9, atol=1e-12)
    if i < 8:
        assert not np.allclose(da[i + 1:-1], db[i + 1:-1])  # later points do react


def test_noise_only_in_training_mode_and_first_point_exempt():
    model = _hyperpm()
    hs, hc, pc = _inputs(0)
    clean = model.planned_control_points(pc)
    assert_close(model.planned_control_points(pc, training=False, key=jax.random.PRNGKey(3)),
                 clean)
    noisy = model.planned_control_points(pc, training=True, key=jax.random.PRNGKey(3))
    assert_close(noisy[0], clean[0])
    assert not np.allclose(noisy[1:], clean[1:])
    ratio = np.asarray(noisy[1:] / clean[1:]).ravel()
    assert 0.05 < np.std(ratio) < 0.5  # σ_robust = 0.2
    out_eval = model(hs, hc, pc)[0]
    assert_close(model(hs, hc, pc, key=jax.random.PRNGKey(9))[0], out_eval)
    with pytest.raises(ValueError, match="PRNG key"):
        model(hs, hc, pc, training=True)


def test_hyperpm_starts_at_theta_const():
    model = _hyperpm()
    for seed in range(3):
        cp, dev = model(*_inputs(seed))
        assert cp.shape == (10, 5)
        assert_close(cp, np.tile(THETA0, (10, 1)), rtol=1e-2)
        assert float(jnp.abs(dev).max()) < 1e-2
    assert_close(model.theta_const, THETA0, rtol=1e-6)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 1000), delta_max=st.sampled_from([0.25, 0.75, 1.0]))
def test_theta_stays_within_delta_max_bounds(seed, delta_max):
    model = _hyperpm(key=seed, delta_max=delta_max, scale_weights=3.0)
    cp, dev = model(*_inputs(seed))
    theta_const = np.asarray(model.theta_const)
    lo, hi = theta_const * (1 - delta_max), theta_const * (1 + delta_max)
    assert (np.asarray(cp) >= lo - 1e-9).all() and (np.asarray(cp) <= hi + 1e-9).all()
    assert_close(cp[-1], theta_const)  # last control point on θ_const
    assert float(jnp.abs(dev).max()) > 0.05 * delta_max  # really far from θ_const


def test_eac_ignores_planned_controls():
    model = _hyperpm(eac=True, scale_weights=0.7)
    hs, hc, pc = _inputs(0)
    assert_close(model(hs, hc, pc)[0], model(hs, hc, -3 * pc)[0])


@pytest.mark.parametrize("spec", [
    PredictorSpec("const_l", "long", 8),
    PredictorSpec("hd_l", "long", 8, architecture=HyperDynamicsConfig(8, 32)),
    PredictorSpec("res", "long", 8, architecture=ResidualConfig((16,))),
], ids=lambda s: s.name)
def test_baselines_start_at_theta_init_and_are_constant(spec):
    model = build_predictor(spec, PENDULUM, NORM, horizon=H, theta_init=THETA0,
                            key=jax.random.PRNGKey(0), dtype=jnp.float64)
    cp, dev = model(*_inputs(1))
    assert cp.shape[0] == 1 and model.n_control_points == 1
    assert_close(cp[0, :5], THETA0, rtol=1e-3)
    assert_close(dev, np.zeros_like(dev))


def test_spec_round_trip():
    spec = PredictorSpec("hyperpm", "long", 128, 0.05, HyperPMConfig(25, 4, 8))
    assert PredictorSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(ValueError, match="mode"):
        PredictorSpec("x", "medium", 4)


def test_parameter_trajectory_fn_matches_the_spline_and_extends_with_theta_const():
    from hypermpc import bspline
    from hypermpc.predictors.inference import parameter_trajectory_fn

    model = _hyperpm(scale_weights=0.7)
    hs, hc, pc = _inputs(3)
    horizon = (H - 1) * 0.01
    times = np.arange(120) * 0.0073  # another step size, past the trained horizon too
    theta = parameter_trajectory_fn(model, times, horizon)(hs, hc, pc)
    cp, _ = model(hs, hc, pc)
    expected = bspline.parameter_trajectory(np.asarray(cp), times, horizon,
                                            np.asarray(model.theta_const))
    assert_close(theta, expected, rtol=1e-9, atol=1e-12)
    assert (times > horizon).any()
    assert_close(theta[times > horizon], np.tile(model.theta_const, ((times > horizon).sum(),
                                                                     1)))


def test_gru_encoder_is_the_equinox_cell_applied_in_sequence():
    from hypermpc.predictors._base import GRUEncoder

    enc = GRUEncoder(4, 6, key=jax.random.PRNGKey(3))
    enc = jax.tree_util.tree_map(
        lambda a: a.astype(jnp.float64) if eqx.is_inexact_array(a) else a, enc)
    feats = jnp.asarray(np.random.default_rng(0).normal(size=(9, 4)))
    h = jnp.zeros(6)
    for t in range(9):
        h = enc.cell(feats[t], h)
    assert_close(enc(feats), h, rtol=1e-13)


@pytest.mark.parametrize("spec", [
    PredictorSpec("hd_l", "long", 8, architecture=HyperDynamicsConfig(4, 8)),
    PredictorSpec("hyperpm", "long", 8, 0.05, HyperPMConfig(10, 4, 6, 16, delta_max=0.5)),
])
def test_varying_points_are_the_varying_columns_of_the_full_points(spec):
    from hypermpc.models import QUADROTOR

    for model in (PENDULUM, QUADROTOR):  # every parameter varies / only the forces vary
        norm = HistoryNormaliser.fit(model, np.ones((1, model.nx)), np.ones((1, model.nu)))
        pred = build_predictor(spec, model, norm, horizon=H, key=jax.random.PRNGKey(0),
                               dtype=jnp.float64)
        rng = np.random.default_rng(1)
        args = (jnp.asarray(rng.normal(size=(T_O, model.nx))),
                jnp.asarray(rng.normal(size=(T_O, model.nu))),
                jnp.asarray(rng.normal(size=(H, model.nu))))
        full, _ = pred(*args)
        points, _ = pred.varying_points(*args)
        varying = list(pred.varying)
        assert varying == list(model.varying_indices)
        assert_close(full[:, varying], points, rtol=0)
        others = np.asarray([i for i in range(model.n_params) if i not in varying], dtype=int)
        assert_close(full[:, others], np.broadcast_to(pred.theta_const[others],
                                                      (full.shape[0], others.size)), rtol=0)


def test_freezing_theta_const_leaves_it_out_of_the_trained_arrays_and_only_it():
    from hypermpc.errors import ConfigError
    from hypermpc.training.core import partition

    def leaves(tree):
        return jax.tree_util.tree_leaves(tree)

    model = _hyperpm()
    trained, _ = partition(model)
    held, rest = partition(model, freeze_theta_const=True)
    assert len(leaves(held)) == len(leaves(trained)) - 1  # the anchor alone left out
    assert held.raw_const is None and rest.raw_const is model.raw_const
    assert held.upscale.weight is not None  # the networks still train
    const = build_predictor(PredictorSpec("const_l", "long", 8), PENDULUM, NORM, horizon=H,
                            theta_init=THETA0, key=jax.random.PRNGKey(0))
    assert leaves(partition(const)[0]) and not leaves(partition(const, True)[0])
    hd = build_predictor(PredictorSpec("hd_l", "long", 8,
                                       architecture=HyperDynamicsConfig(8, 32)),
                         PENDULUM, NORM, horizon=H, theta_init=THETA0, key=jax.random.PRNGKey(0))
    with pytest.raises(ConfigError, match="no trained θ_const"):
        partition(hd, freeze_theta_const=True)
