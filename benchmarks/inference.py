"""Single-sample HyperPM inference latency (history + planned controls -> θ trajectory).

Jitted with the trained weights closed over (``parameter_trajectory_fn``, what HyperMPC
calls every control step), one sample, median over >= 1000 calls, including the evaluation
of the parameter spline at the 250 horizon samples. Beside it, measured in the same run,
what bounds it from below:

- ``hyperpm_inference_dispatch_ms``: a jitted call with the same three arguments that does
  almost nothing (the cost of calling any compiled function from Python);
- ``hyperpm_inference_encoder_ms``: the GRU encoder alone (its recurrence over the history
  is a loop of one matrix-vector product and two fused element-wise kernels per sample,
  which XLA's CPU runtime executes one after the other);
- ``hyperpm_inference_gru_step_us``: the encoder's time less the dispatch, per history
  sample.

Usage: ``python benchmarks/inference.py``.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
from _common import HISTORY, HORIZON, median_ms, paper_hyperpm, random_windows

from hypermpc.predictors.inference import parameter_trajectory_fn


def run(calls: int = 2000) -> dict:
    predictor = paper_hyperpm()
    # the 250 horizon samples at 0.01 s, as the training rollout's state times
    infer = parameter_trajectory_fn(predictor, np.arange(HORIZON) * 0.01,
                                    horizon=(HORIZON - 1) * 0.01)
    hs, hc, pc, _ = (jnp.asarray(a[0]) for a in random_windows(1))
    med, p90 = median_ms(lambda: infer(hs, hc, pc).block_until_ready(), calls, warmup=20)
    dispatch = jax.jit(lambda a, b, c: a[0, 0] + b[0, 0] + c[0, 0])
    floor, _ = median_ms(lambda: dispatch(hs, hc, pc).block_until_ready(), calls, warmup=20)
    encode = jax.jit(lambda a, b: predictor.encoder(predictor.normaliser(a, b)))
    encoder, _ = median_ms(lambda: encode(hs, hc).block_until_ready(), calls, warmup=20)
    return {"hyperpm_inference_ms": med, "hyperpm_inference_ms_p90": p90,
            "hyperpm_inference_dispatch_ms": floor, "hyperpm_inference_encoder_ms": encoder,
            "hyperpm_inference_gru_step_us": (encoder - floor) * 1e3 / HISTORY,
            "inference_history": HISTORY, "inference_calls": calls}


if __name__ == "__main__":
    print(json.dumps(run()))
