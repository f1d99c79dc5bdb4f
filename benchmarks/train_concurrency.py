"""Two trainings at a time, as the job pool runs them: do they fight for the cores?

Starts two worker processes that each train one predictor (the pendulum's and the drone's
HyperPM: ``make_train_epoch`` on random windows) and, once both have compiled, times their
steps over the same wall-clock window. Four settings of the two processes:

- ``default``: no affinity, XLA's default intra-op threads;
- ``one_thread``: XLA's Eigen thread pool off (``--xla_cpu_multi_thread_eigen=false``);
- ``pinned``: each process on its own core (``os.sched_setaffinity``), what
  :class:`~hypermpc.experiment.executors.ProcessExecutor` does;
- ``pinned_one_thread``: both.

Usage: ``python benchmarks/train_concurrency.py [--seconds 15]``; the last line is JSON
(``train_ms_<setting>_<system>`` and the pinned/default ratio per system).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

CHILD = """
import os, sys, time
sys.path.insert(0, {here!r})
import jax, jax.numpy as jnp, numpy as np
import train_step as ts
from hypermpc.training.core import make_optimizer, make_train_epoch, parameter_basis, partition
system, name, go, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
predictor, spec, data, horizon, weights = ts._predictor(system, name)
optimizer = make_optimizer(5e-4, 0.01, 5e-4, "global_norm")
params, static = partition(predictor)
opt_state = optimizer.init(params)
order = jnp.asarray(np.stack([np.random.default_rng(s).permutation(data.states.shape[0])[:128]
                              for s in range(10)]))
key = jax.random.PRNGKey(0)
epoch = make_train_epoch(optimizer, basis=parameter_basis(predictor.n_control_points,
                                                          horizon - 1),
                         dt=0.01, n_steps=horizon - 1, weights=weights, n_reg=spec.n_reg)
run = lambda: epoch(params, static, opt_state, data, order, key)[3]["loss"].block_until_ready()
run()
open(go + "." + system, "w").close()
while not os.path.exists(go):
    time.sleep(0.005)
t0, calls = time.perf_counter(), 0
while time.perf_counter() - t0 < seconds:
    run()
    calls += 1
print((time.perf_counter() - t0) / (calls * order.shape[0]) * 1e3)
"""

SETTINGS = {
    "default": ("", False),
    "one_thread": ("--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1", False),
    "pinned": ("", True),
    "pinned_one_thread": ("--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
                          True),
}
JOBS = (("pendulum", "hyperpm"), ("drone", "hyperpm"))


def _pair(flags: str, pinned: bool, seconds: float) -> dict[str, float]:
    cores = sorted(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory() as tmp:
        go = str(Path(tmp) / "go")
        procs = []
        for i, (system, name) in enumerate(JOBS):
            env = {**os.environ, "XLA_FLAGS": flags}
            core = {cores[i % len(cores)]}
            procs.append(subprocess.Popen(
                [sys.executable, "-c", CHILD.format(here=str(HERE)), system, name, go,
                 str(seconds)], stdout=subprocess.PIPE, text=True, env=env,
                preexec_fn=(lambda core=core: os.sched_setaffinity(0, core)) if pinned
                else None))
        while not all(Path(f"{go}.{system}").exists() for system, _ in JOBS):
            if any(p.poll() is not None for p in procs):
                raise RuntimeError("a training process ended before it was ready")
            time.sleep(0.05)
        Path(go).touch()
        return {system: float(p.communicate()[0].strip().splitlines()[-1])
                for (system, _), p in zip(JOBS, procs, strict=True)}


def run(seconds: float = 15.0) -> dict:
    results = {"cpu_count": os.cpu_count(), "seconds": seconds}
    for setting, (flags, pinned) in SETTINGS.items():
        for system, ms in _pair(flags, pinned, seconds).items():
            results[f"train_ms_{setting}_{system}"] = ms
    for system, _ in JOBS:
        results[f"pinned_over_default_{system}"] = (results[f"train_ms_pinned_{system}"]
                                                    / results[f"train_ms_default_{system}"])
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    print(json.dumps(run(parser.parse_args().seconds)))
