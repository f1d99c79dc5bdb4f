"""JIT hygiene: the training step and evaluation compile once, not per call."""

import jax
import jax.numpy as jnp
import numpy as np

from hypermpc.models import PENDULUM, DynamicsModel
from hypermpc.predictors import HistoryNormaliser, HyperPMConfig, PredictorSpec, build_predictor
from hypermpc.training.core import (
    Batch,
    make_eval_fn,
    make_optimizer,
    make_train_step,
    parameter_basis,
    partition,
)

TRACES = {"count": 0}


def _counting_dynamics(ops, x, u, theta):
    TRACES["count"] += 1  # runs at trace time only
    return PENDULUM.dynamics(ops, x, u, theta)


COUNTING = DynamicsModel("counting_pendulum", PENDULUM.states, PENDULUM.controls,
                         PENDULUM.parameters, _counting_dynamics)


def _batch(seed, n=8, history=6, horizon=20):
    rng = np.random.default_rng(seed)
    return Batch(jnp.asarray(rng.normal(size=(n, history, 2))),
                 jnp.asarray(rng.uniform(-1, 1, (n, history, 1))),
                 jnp.asarray(rng.uniform(-1, 1, (n, horizon, 1))),
                 jnp.asarray(rng.normal(size=(n, horizon, 2))))


def test_train_step_and_eval_do_not_recompile_per_call():
    norm = HistoryNormaliser.fit(COUNTING, np.array([[0.0, 10.0]]), np.array([[1.0]]))
    spec = PredictorSpec("hyperpm", "long", 8, 0.05, HyperPMConfig(6, 4, 4, 8))
    predictor = build_predictor(spec, COUNTING, norm, horizon=20, key=jax.random.PRNGKey(0))
    optimizer = make_optimizer(1e-3, 0.01, 1.0, "global_norm")
    params, static = partition(predictor)
    opt_state = optimizer.init(params)
    basis = parameter_basis(6, 19)
    step = make_train_step(optimizer, basis=basis, dt=0.01, n_steps=19, weights=np.ones(2),
                           n_reg=0.05)
    params, opt_state, _ = step(params, static, opt_state, _batch(0), jax.random.PRNGKey(0))
    after_first = TRACES["count"]
    assert after_first > 0
    for seed in range(1, 6):
        params, opt_state, metrics = step(params, static, opt_state, _batch(seed),
                                          jax.random.PRNGKey(seed))
    assert np.isfinite(float(metrics["loss"]))
    assert TRACES["count"] == after_first

    evaluate = make_eval_fn(basis=basis, dt=0.01, n_steps=19, weights=np.ones(2))
    evaluate(predictor, _batch(0))
    after_eval = TRACES["count"]
    for seed in range(1, 4):
        evaluate(predictor, _batch(seed))
    assert TRACES["count"] == after_eval
