"""Single-sample HyperPM inference latency (history + planned controls -> θ trajectory).

Jitted, one sample, median over >= 1000 calls, including the evaluation of the parameter
spline at the 250 horizon samples. Usage: ``python benchmarks/inference.py``.
"""

from __future__ import annotations

import json

import equinox as eqx
import jax.numpy as jnp
from _common import HORIZON, median_ms, paper_hyperpm, random_windows

from hypermpc.bspline import basis_matrix


def run(calls: int = 2000) -> dict:
    predictor = paper_hyperpm()
    basis = jnp.asarray(basis_matrix(predictor.n_control_points,
                                     jnp.linspace(0, 1, HORIZON)), jnp.float32)

    @eqx.filter_jit
    def infer(model, hs, hc, pc):
        control_points, _ = model(hs, hc, pc)
        return basis @ control_points  # [H, P] parameter trajectory

    hs, hc, pc, _ = (jnp.asarray(a[0]) for a in random_windows(1))
    med, p90 = median_ms(lambda: infer(predictor, hs, hc, pc).block_until_ready(), calls,
                         warmup=20)
    return {"hyperpm_inference_ms": med, "hyperpm_inference_ms_p90": p90,
            "inference_calls": calls}


if __name__ == "__main__":
    print(json.dumps(run()))
