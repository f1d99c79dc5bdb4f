"""Shared test settings and fixtures.

Tiers: ``tests/unit`` (the default ``python -m pytest``: pure functions, seconds each),
``tests/integration`` (commands and training runs on tiny data) and ``tests/e2e`` (whole
experiments, killed processes, Ray); ``python -m pytest tests`` runs all three, as CI does.
Float64 JAX for tight tolerances; one closeness helper; one tiny pendulum dataset, one tiny
pendulum experiment and one toy-system experiment for the whole session; JAX's persistent
compilation cache, shared with the processes the tests start, so a program compiled once is
not compiled again; and XLA's backend optimisation off: the tests' programs run a few steps
each, so compiling them costs more than running them (a third of the end-to-end tier's
time).
"""

import os
import tempfile
from pathlib import Path

# before JAX is imported, here and in every process a test starts (they inherit it)
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      str(Path(tempfile.gettempdir()) / "hypermpc-tests-jax-cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_backend_optimization_level=0").strip()

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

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


def _shared(path, what: str):
    """``path`` from ../shared/data, or a skip naming ``what`` on a machine without it and a
    failure under CI (``CI=true``), which always has shared/ beside the checkout."""
    import os

    if path is None:
        message = f"{what} is not present"
        if os.environ.get("CI") == "true":
            pytest.fail(message + " (CI=true: shared/ must be beside the checkout)")
        pytest.skip(message)
    return path


def require_f1tenth_log():
    """The real F1TENTH log from ../shared/data (see :func:`_shared`)."""
    from hypermpc.systems.f1tenth import find_default_csv

    return _shared(find_default_csv(),
                   "the F1TENTH log ../shared/data/f1tenth/lab_rss1_test.csv")


def lab_track(name):
    """A lab track's file from ../shared/data/tracks/lab (see :func:`_shared`)."""
    from hypermpc.systems.racing.track import lab_track_dir

    return _shared(lab_track_dir(), "../shared/data/tracks/lab") / f"{name}.csv"


def write_circle_track(path, radius=2.0, points=240, width=0.3,
                       header="x_m,y_m,w_tr_right_m,w_tr_left_m"):
    """A TUM-format file of a counter-clockwise circle (no header with ``header=None``)."""
    angle = np.linspace(0, 2 * np.pi, points, endpoint=False)
    rows = np.column_stack([radius * np.cos(angle), radius * np.sin(angle),
                            np.full(points, width), np.full(points, width)])
    text = (header + "\n" if header is not None else "") + "\n".join(
        ",".join(f"{v:.6f}" for v in row) for row in rows)
    path.write_text(text + "\n")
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


@pytest.fixture(scope="session")
def pendulum_data(tmp_path_factory):
    """12 pendulum episodes (seed 1), generated once for the session; read-only."""
    from click.testing import CliRunner

    from hypermpc.cli import main

    out = tmp_path_factory.mktemp("shared") / "pendulum_data"
    result = CliRunner().invoke(main, ["generate", "pendulum", "--out", str(out), "--episodes",
                                       "12", "--seed", "1"])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="session")
def pendulum_tiny(tmp_path_factory, pendulum_data):
    """``hypermpc reproduce pendulum --preset tiny`` on :func:`pendulum_data`, run once for
    the session (its folder; read-only)."""
    from click.testing import CliRunner

    from hypermpc.cli import main

    out = tmp_path_factory.mktemp("shared") / "pendulum_tiny"
    result = CliRunner().invoke(main, ["reproduce", "pendulum", "--preset", "tiny", "--out",
                                       str(out), "--data", str(pendulum_data)])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="session")
def toy_experiment(tmp_path_factory):
    """The toy system's ``hypermpc reproduce TOY --preset tiny`` (``tests/toy_system.py``),
    run once for the session: tests read it, copy it or run it again with
    ``--reuse-runs`` (the same numbers)."""
    from click.testing import CliRunner

    from hypermpc.cli import main

    toy = f"{Path(__file__).resolve().parent / 'toy_system.py'}:TOY"
    out = tmp_path_factory.mktemp("engine") / "toy"
    result = CliRunner().invoke(main, ["reproduce", toy, "--preset", "tiny", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out
