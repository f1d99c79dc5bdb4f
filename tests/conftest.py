"""Shared test settings: float64 JAX for tight tolerances, one closeness helper."""

import jax
import numpy as np
import pytest
from hypothesis import settings

jax.config.update("jax_enable_x64", True)
# Property tests draw the same examples on every run: CI results do not depend on luck.
settings.register_profile("hypermpc", derandomize=True, deadline=None)
settings.load_profile("hypermpc")


def assert_close(actual, expected, *, atol=0.0, rtol=1e-10, what=""):
    """The one helper for close-enough comparisons in this suite."""
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), atol=atol, rtol=rtol,
                               err_msg=what)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def require_f1tenth_log():
    """The real F1TENTH log from ../shared/data: a skip on a machine without it, a failure
    under CI (``CI=true``), which always has shared/ beside the checkout."""
    import os

    from hypermpc.systems.f1tenth import find_default_csv

    path = find_default_csv()
    if path is None:
        message = "the F1TENTH log ../shared/data/f1tenth/lab_rss1_test.csv is not present"
        if os.environ.get("CI") == "true":
            pytest.fail(message + " (CI=true: shared/ must be beside the checkout)")
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def f1tenth_csv():
    return require_f1tenth_log()


def write_constant_run(run_dir, model, theta, system="pendulum"):
    """A run directory holding a constant predictor with the given θ (no training)."""
    from pathlib import Path

    from hypermpc.data import DatasetSchema
    from hypermpc.predictors import ConstantPredictor, PredictorSpec
    from hypermpc.training.checkpoint import BEST_FILE, RunHistory, save_weights
    from hypermpc.training.config import TrainConfig
    from hypermpc.training.run_config import NormaliserConfig, RunConfig

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True)
    spec = PredictorSpec("const_l", "long", 1, init_from=None)
    schema = DatasetSchema(model=model.name, sample_time=0.01,
                           states={n: n for n in model.state_names},
                           controls={n: n for n in model.control_names})
    config = RunConfig.for_model(
        model, system=system, preset="quick", predictor=spec,
        normaliser=NormaliserConfig((False,) * model.nx, (1.0,) * model.nx, (1.0,) * model.nu),
        history=5, horizon=20, stride_test=5, sample_time=0.01,
        theta_init=tuple(float(v) for v in theta), train=TrainConfig(epochs=1),
        state_weights=(1.0,) * model.nx, schema=schema, split={"train": (), "val": (),
                                                             "test": ()})
    config.write(run_dir)
    save_weights(run_dir / BEST_FILE, ConstantPredictor(model, np.asarray(theta, float)))
    RunHistory("completed", 1, best_epoch=0, best_val_error=0.0,
               history=[{"epoch": 0, "train_loss": 0.0, "val_error": 0.0}]).write(run_dir)
    return run_dir
