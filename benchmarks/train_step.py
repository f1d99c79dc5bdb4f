"""Training-step time of the pendulum HyperPM: batch 128, 250-step horizon, CPU, float32.

Usage: ``python benchmarks/train_step.py`` (prints one JSON line).
"""

from __future__ import annotations

import json
import time

import jax
import numpy as np
from _common import HORIZON, median_ms, paper_hyperpm, random_windows

from hypermpc.training.core import (
    Batch,
    make_optimizer,
    make_train_step,
    parameter_basis,
    partition,
)


def run(batch_size: int = 128, repeats: int = 30) -> dict:
    predictor = paper_hyperpm()
    optimizer = make_optimizer(5e-4, 0.01, 5e-4, "global_norm")
    params, static = partition(predictor)
    opt_state = optimizer.init(params)
    step = make_train_step(optimizer, basis=parameter_basis(predictor.n_control_points,
                                                            HORIZON - 1),
                           dt=0.01, n_steps=HORIZON - 1, weights=np.ones(2), n_reg=0.05)
    batch = Batch(*(jax.numpy.asarray(a) for a in random_windows(batch_size)))
    key = jax.random.PRNGKey(0)
    state = {"params": params, "opt": opt_state}
    t0 = time.perf_counter()
    jax.block_until_ready(step(params, static, opt_state, batch, key))
    compile_s = time.perf_counter() - t0

    def one():
        p, o, m = step(state["params"], static, state["opt"], batch, key)
        jax.block_until_ready(m["loss"])
        state["params"], state["opt"] = p, o

    med, p90 = median_ms(one, repeats)
    return {"train_step_ms": med, "train_step_ms_p90": p90, "train_step_compile_s": compile_s,
            "train_batch": batch_size, "train_horizon": HORIZON,
            "cpu_devices": len(jax.devices("cpu"))}


if __name__ == "__main__":
    print(json.dumps(run()))
