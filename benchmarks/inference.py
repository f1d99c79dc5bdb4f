"""Single-sample HyperPM inference latency (history + planned controls -> θ trajectory).

Jitted with the trained weights closed over (``parameter_trajectory_fn``, what HyperMPC
calls every control step), one sample, median over >= 1000 calls, including the evaluation
of the parameter spline at the 250 horizon samples. Usage: ``python benchmarks/inference.py``.
"""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
from _common import HORIZON, median_ms, paper_hyperpm, random_windows

from hypermpc.predictors.inference import parameter_trajectory_fn


def run(calls: int = 2000) -> dict:
    predictor = paper_hyperpm()
    # the 250 horizon samples at 0.01 s, as the training rollout's state times
    infer = parameter_trajectory_fn(predictor, np.arange(HORIZON) * 0.01,
                                    horizon=(HORIZON - 1) * 0.01)
    hs, hc, pc, _ = (jnp.asarray(a[0]) for a in random_windows(1))
    med, p90 = median_ms(lambda: infer(hs, hc, pc).block_until_ready(), calls, warmup=20)
    return {"hyperpm_inference_ms": med, "hyperpm_inference_ms_p90": p90,
            "inference_calls": calls}


if __name__ == "__main__":
    print(json.dumps(run()))
