"""Helpers shared by the benchmark scripts: a paper-sized pendulum HyperPM and timers."""

from __future__ import annotations

import datetime
import json
import os
import subprocess
import time
from pathlib import Path

import jax
import numpy as np

from hypermpc.models import PENDULUM
from hypermpc.predictors import HistoryNormaliser, build_predictor
from hypermpc.systems.pendulum.system import PAPER

HISTORY, HORIZON = PAPER.history, PAPER.horizon


def paper_hyperpm(seed: int = 0):
    """The paper preset's pendulum HyperPM (25 control points, GRU 4, 8 features)."""
    normaliser = HistoryNormaliser.fit(PENDULUM, np.array([[0.0, 20.0]]), np.array([[1.0]]))
    return build_predictor(PAPER.spec("hyperpm"), PENDULUM, normaliser, horizon=HORIZON,
                           key=jax.random.PRNGKey(seed))


def write_results(path: Path, figures: dict) -> None:
    """``figures`` with the machine, the versions, the commit and the date, as JSON."""
    from hypermpc._env import environment

    try:
        commit = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), "rev-parse",
                                 "HEAD"], capture_output=True, text=True, check=True
                                ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    Path(path).write_text(json.dumps({
        "figures": figures, "environment": environment(), "cpu_count": os.cpu_count(),
        "commit": commit,
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d")}, indent=1) + "\n")


def random_windows(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, HISTORY, 2)).astype(np.float32),
            rng.uniform(-1, 1, (n, HISTORY, 1)).astype(np.float32),
            rng.uniform(-1, 1, (n, HORIZON, 1)).astype(np.float32),
            (rng.normal(size=(n, HORIZON, 2)) * [1.0, 5.0]).astype(np.float32))


def median_ms(fn, repeats: int, warmup: int = 3) -> tuple[float, float]:
    """Median and 90th percentile wall time of ``fn()`` in milliseconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times = np.asarray(times) * 1e3
    return float(np.median(times)), float(np.percentile(times, 90))
