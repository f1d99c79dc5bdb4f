"""Training: the no-backlash sanity check, model selection, checkpoints, resume, NaN stop."""

import json
from dataclasses import replace

import equinox as eqx
import jax
import numpy as np
import pytest

from hypermpc.data import load_dataset, make_windows, split_episodes
from hypermpc.models import PENDULUM
from hypermpc.predictors import HistoryNormaliser, HyperPMConfig, PredictorSpec, build_predictor
from hypermpc.systems.pendulum.data import generate_pendulum_data
from hypermpc.systems.pendulum.sim import MOTOR_INERTIA
from hypermpc.training import checkpoint as ckpt
from hypermpc.training.trainer import TrainConfig, TrainingDiverged, evaluate_windows, fit, to_batch

HISTORY, HORIZON = 10, 100


@pytest.fixture(scope="module")
def no_backlash_windows(tmp_path_factory):
    folder = tmp_path_factory.mktemp("nb")
    generate_pendulum_data(folder, n_episodes=10, seed=3, backlash=False, episode_s=3.0)
    data = load_dataset(folder, PENDULUM, min_length=HISTORY + HORIZON)
    train, val, test = split_episodes(data.ids, seed=0)
    return tuple(make_windows(data.subset(ids), HISTORY, HORIZON, stride=10)
                 for ids in (train, val, test))


def _const_l(train):
    norm = HistoryNormaliser.fit(PENDULUM, train.history_states, train.history_controls)
    spec = PredictorSpec("const_l", "long", 16, init_from=None)
    return spec, build_predictor(spec, PENDULUM, norm, horizon=HORIZON,
                                 key=jax.random.PRNGKey(0))


def test_const_l_reaches_near_zero_error_without_backlash(no_backlash_windows, tmp_path):
    # The paper's sanity check: with no backlash the analytic model is exact.
    train, val, test = no_backlash_windows
    spec, predictor = _const_l(train)
    initial, _, _ = evaluate_windows(predictor, to_batch(test), dt=0.01, weights=np.ones(2))
    config = TrainConfig(epochs=40, lr=2e-2, lr_schedule="cosine")
    result = fit(predictor, spec, config, train, val, dt=0.01, weights=np.ones(2),
                 run_dir=tmp_path / "run")
    final, _, _ = evaluate_windows(result.predictor, to_batch(test), dt=0.01,
                                   weights=np.ones(2))
    assert np.mean(initial) > 0.05
    assert np.mean(final) < 2e-3 * np.mean(initial), (np.mean(initial), np.mean(final))
    # The identified parameters are the physical ones: the rod (m = 1, l = 0.5, r = 0.01)
    # turns with the motor rotor I_m, so I = m (l²/3 + r²/4) + I_m and the model's
    # gravity term 3g / (2 l_model) equals m g (l/2) / I, its input gain 3 gr / (m l_model²)
    # equals 1 / I (only gr/m is identifiable), and b/m = 0.05 l_model² / (3 I).
    inertia = 1.0 * (0.5**2 / 3 + 0.01**2 / 4) + MOTOR_INERTIA
    l_model = 3 * 9.81 / (2 * 9.81 * 0.25 / inertia)
    theta = np.asarray(result.predictor.theta_const)
    assert abs(theta[1] - l_model) < 0.01 * l_model
    assert abs(theta[4] / theta[0] - l_model**2 / (3 * inertia)) < 0.03 * l_model**2 / (3 * inertia)
    assert abs(theta[2] / theta[0] - 0.05 * l_model**2 / (3 * inertia)) < 0.1 * 0.08


def test_best_epoch_is_selected_and_checkpoint_round_trips(no_backlash_windows, tmp_path):
    train, val, _ = no_backlash_windows
    spec, predictor = _const_l(train)
    run_dir = tmp_path / "run"
    config = TrainConfig(epochs=3, steps_per_epoch=5, lr=1e-2)
    run_config = _run_config(spec, train, config)
    result = fit(predictor, spec, config, train, val, dt=0.01, weights=np.ones(2),
                 run_dir=run_dir, run_config=run_config)
    history = json.loads((run_dir / ckpt.HISTORY_FILE).read_text())
    errors = [h["val_error"] for h in history["history"]]
    assert history["best_epoch"] == int(np.argmin(errors)) == result.best_epoch
    assert history["status"] == "completed" and history["epochs"] == 3
    loaded, _ = ckpt.load_run(run_dir)
    np.testing.assert_allclose(loaded.theta_const, result.predictor.theta_const, rtol=0)


def _run_config(spec, train, config):
    from hypermpc.data import DatasetSchema
    from hypermpc.training.run_config import NormaliserConfig, RunConfig

    normaliser = HistoryNormaliser.fit(PENDULUM, train.history_states, train.history_controls)
    schema = DatasetSchema(model="pendulum", sample_time=0.01, states={"q": "q", "dq": "dq"},
                           controls={"tau": "tau"})
    return RunConfig.for_model(
        PENDULUM, system="pendulum", preset="test", predictor=spec,
        normaliser=NormaliserConfig.of(normaliser), history=HISTORY, horizon=HORIZON,
        stride_test=10, sample_time=0.01, theta_init=tuple(PENDULUM.nominal.tolist()),
        train=config, state_weights=(1.0, 1.0), schema=schema,
        split={"train": (), "val": (), "test": ()})


@pytest.mark.parametrize("spec", [
    PredictorSpec("const_l", "long", 16, init_from=None),
    PredictorSpec("hyperpm", "long", 16, n_reg=0.05, architecture=HyperPMConfig(
        n_control_points=5, gru_size=4, features=4, hidden2=8))], ids=["const_l", "hyperpm"])
def test_resume_after_an_interruption_repeats_the_uninterrupted_epochs_bit_for_bit(
        no_backlash_windows, tmp_path, spec):
    # HyperPM draws σ_robust noise from the PRNG key and every model shuffles with the
    # numpy generator: both states must survive the interruption.
    train, val, _ = no_backlash_windows
    norm = HistoryNormaliser.fit(PENDULUM, train.history_states, train.history_controls)
    predictor = build_predictor(spec, PENDULUM, norm, horizon=HORIZON, key=jax.random.PRNGKey(0))
    config = TrainConfig(epochs=5, steps_per_epoch=3, lr=1e-2, seed=7)
    full = fit(predictor, spec, config, train, val, dt=0.01, weights=np.ones(2),
               run_dir=tmp_path / "full")
    fit(predictor, spec, replace(config, epochs=2), train, val, dt=0.01, weights=np.ones(2),
        run_dir=tmp_path / "part")
    resumed = fit(predictor, spec, config, train, val, dt=0.01, weights=np.ones(2),
                  run_dir=tmp_path / "part", resume=True)
    assert [h["epoch"] for h in resumed.history] == [0, 1, 2, 3, 4]
    for a, b in zip(full.history, resumed.history, strict=True):
        assert (a["train_loss"], a["val_error"]) == (b["train_loss"], b["val_error"])
    same = jax.tree_util.tree_map(lambda x, y: bool(np.array_equal(x, y)),
                                  eqx.filter(full.predictor, eqx.is_array),
                                  eqx.filter(resumed.predictor, eqx.is_array))
    assert all(jax.tree_util.tree_leaves(same))
    assert ckpt.RunHistory.read(tmp_path / "part").status == "completed"


def test_nan_loss_stops_and_keeps_the_best_checkpoint(no_backlash_windows, tmp_path):
    train, val, _ = no_backlash_windows
    spec, predictor = _const_l(train)
    bad = replace(train, states=train.states.copy())
    bad.states[5:, 3] = np.nan  # every batch after the first few holds NaN targets
    run_dir = tmp_path / "nan"
    with pytest.raises(TrainingDiverged, match="best checkpoint") as info:
        fit(predictor, spec, TrainConfig(epochs=3, steps_per_epoch=50, lr=1e-2), bad, val,
            dt=0.01, weights=np.ones(2), run_dir=run_dir)
    assert info.value.result.status == "diverged"
    assert "--lr" not in str(info.value)  # the message suggests only what exists
    assert (run_dir / ckpt.BEST_FILE).exists()
    history = ckpt.RunHistory.read(run_dir)
    assert history.status == "diverged" and "loss nan" in history.reason
    assert np.isfinite(np.asarray(info.value.result.predictor.theta_const)).all()


def test_an_epoch_call_takes_the_same_steps_as_one_call_per_step():
    from hypermpc.training.core import (
        Batch,
        make_optimizer,
        make_train_epoch,
        make_train_step,
        parameter_basis,
        partition,
    )

    rng = np.random.default_rng(0)
    n, history, horizon = 24, 6, 20
    data = Batch(*(jax.numpy.asarray(a) for a in (
        rng.normal(size=(n, history, 2)), rng.uniform(-1, 1, (n, history, 1)),
        rng.uniform(-1, 1, (n, horizon, 1)), rng.normal(size=(n, horizon, 2)))))
    norm = HistoryNormaliser.fit(PENDULUM, np.asarray(data.history_states),
                                 np.asarray(data.history_controls))
    spec = PredictorSpec("hyperpm", "long", 8, 0.05, HyperPMConfig(6, 4, 4, 8))
    predictor = build_predictor(spec, PENDULUM, norm, horizon=horizon,
                                key=jax.random.PRNGKey(0), dtype=jax.numpy.float64)
    optimizer = make_optimizer(1e-2, 0.01, 1.0, "global_norm")
    params, static = partition(predictor)
    kwargs = dict(basis=parameter_basis(6, horizon - 1), dt=0.01, n_steps=horizon - 1,
                  weights=np.ones(2), n_reg=0.05)
    order = np.stack([rng.permutation(n)[:8] for _ in range(4)])
    key = jax.random.PRNGKey(5)

    step = make_train_step(optimizer, **kwargs)
    p, o, k, losses = params, optimizer.init(params), key, []
    for idx in order:
        k, sub = jax.random.split(k)
        p, o, m = step(p, static, o, data.take(jax.numpy.asarray(idx)), sub)
        losses.append(float(m["loss"]))
    epoch = make_train_epoch(optimizer, **kwargs)
    p2, _, k2, metrics = epoch(params, static, optimizer.init(params), data,
                               jax.numpy.asarray(order), key)
    np.testing.assert_allclose(np.asarray(metrics["loss"]), losses, rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(k2), np.asarray(k))
    for a, b in zip(jax.tree_util.tree_leaves(p2), jax.tree_util.tree_leaves(p), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-14)
