"""Training-step time of HyperPM and the residual models, with a roofline, CPU, float32.

Each predictor is timed in two configurations in the same run:

- ``epoch``: what training does, :func:`~hypermpc.training.core.make_train_epoch`, many
  steps per jitted call under ``lax.scan`` (``--steps-per-call`` of them);
- ``per_call``: one jitted call per step (:func:`~hypermpc.training.core.make_train_step`),
  the configuration training used before, with the predictor's pytree flattened and the
  batch gathered on the host at every step.

The step's arithmetic is XLA's cost analysis of the compiled step (``flops``); the achieved
rate is compared with a float32 matrix product measured in the same run (the rate this
machine attains on dense arithmetic), so ``*_roofline_fraction`` says how far from that
limit a step runs. ``--unroll`` adds the ``epoch`` configuration with other scan unroll
factors of the rollout (how the default of 1 was chosen). ``scan_floor_ms`` times a scan
of the rollout's length whose body is one multiply-add, forward and backward: what the
loop itself costs here, a floor no rollout of that many sequential steps goes below
(``train_step_over_scan_floor`` says how far above it the step is); ``sin_ns_per_element``
what one float32 ``sin`` costs inside such a scan (XLA's CPU ``sin`` is the rollout's most
expensive operation: four per RK4 step and window forward, four ``cos`` backward).

Usage: ``python benchmarks/train_step.py [--system pendulum|drone|all] [--unroll 2,4]``;
the last printed line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import median_ms

from hypermpc.models import PENDULUM, QUADROTOR
from hypermpc.predictors import HistoryNormaliser, build_predictor
from hypermpc.training.core import (
    Batch,
    make_optimizer,
    make_train_epoch,
    make_train_step,
    parameter_basis,
    partition,
)

BATCH = 128


def _windows(model, history: int, horizon: int, n: int, seed: int = 0) -> Batch:
    """Random windows with the shapes and rough scales of the system's data."""
    rng = np.random.default_rng(seed)
    hs = rng.normal(size=(n, history, model.nx))
    states = rng.normal(size=(n, horizon, model.nx))
    if model is QUADROTOR:  # a level attitude, thrusts near hover
        hs[..., 3:7] = states[..., 3:7] = [1.0, 0.0, 0.0, 0.0]
        hc = rng.uniform(3.0, 6.0, (n, history, model.nu))
        pc = rng.uniform(3.0, 6.0, (n, horizon, model.nu))
    else:
        states[..., 1] *= 5.0
        hc = rng.uniform(-1, 1, (n, history, model.nu))
        pc = rng.uniform(-1, 1, (n, horizon, model.nu))
    return Batch(*(jnp.asarray(a, jnp.float32) for a in (hs, hc, pc, states)))


def _predictor(system: str, name: str):
    if system == "pendulum":
        from hypermpc.systems.pendulum.system import PAPER as preset
        model, weights = PENDULUM, np.ones(PENDULUM.nx)
    else:
        from hypermpc.systems.drone.system import DRONE_SYSTEM
        from hypermpc.systems.drone.system import QUICK as preset
        model, weights = QUADROTOR, np.asarray(DRONE_SYSTEM.state_weights, float)
    data = _windows(model, preset.history, preset.horizon, 4 * BATCH)
    normaliser = HistoryNormaliser.fit(model, np.asarray(data.history_states),
                                       np.asarray(data.history_controls))
    spec = preset.spec(name)
    theta_init = None
    if spec.residual is not None:  # on top of a (here untrained) residual network
        res = build_predictor(preset.spec(spec.init_from), model, normaliser,
                              horizon=preset.horizon, key=jax.random.PRNGKey(1))
        theta_init = np.asarray(res.theta_const)
    predictor = build_predictor(spec, model, normaliser, horizon=preset.horizon,
                                theta_init=theta_init, key=jax.random.PRNGKey(0))
    return predictor, spec, data, preset.horizon, weights


def matmul_gflops(n: int = 512, repeats: int = 20) -> float:
    """The float32 rate of an ``n × n`` matrix product on this machine, GFLOP/s."""
    a = jnp.asarray(np.random.default_rng(0).normal(size=(n, n)), jnp.float32)
    f = jax.jit(lambda x: x @ x)
    med, _ = median_ms(lambda: f(a).block_until_ready(), repeats)
    return 2 * n**3 / (med * 1e-3) / 1e9


def sin_ns_per_element(steps: int = 249, batch: int = BATCH, repeats: int = 30) -> float:
    """What one ``sin`` of a float32 costs inside a scan on this machine, ns: a scan of
    ``steps`` iterations on ``[batch]`` with and without a ``sin`` in its body, forward only.
    The pendulum's RK4 step evaluates four (and its backward pass four ``cos``) per window."""
    x0 = jnp.full((batch,), 0.3, jnp.float32)
    xs = jnp.full((steps, batch), 0.999, jnp.float32)

    def run(body):
        def loss(x0, xs):
            return jnp.sum(jax.lax.scan(lambda x, a: (body(x, a), None), x0, xs)[0])
        fn = jax.jit(loss)
        return median_ms(lambda: jax.block_until_ready(fn(x0, xs)), repeats, warmup=3)[0]

    with_sin = run(lambda x, a: jnp.sin(x) * a + 0.3)
    without = run(lambda x, a: x * a + 0.3)
    return (with_sin - without) * 1e6 / (steps * batch)


def scan_floor_ms(steps: int, shape: tuple[int, ...], repeats: int = 20) -> float:
    """Forward and backward of a ``lax.scan`` of ``steps`` iterations whose body is one
    multiply-add on an array of ``shape``: the loop's own cost on this machine, a floor
    under any rollout of that many steps however little arithmetic each step does."""
    x0 = jnp.ones(shape, jnp.float32)
    xs = jnp.full((steps, *shape), 0.999, jnp.float32)

    def loss(x0, xs):
        def body(x, a):
            y = a * x + 0.001
            return y, y
        _, ys = jax.lax.scan(body, x0, xs)
        return jnp.sum(ys)

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)))
    return median_ms(lambda: jax.block_until_ready(grad(x0, xs)), repeats, warmup=3)[0]


def time_predictor(system: str, name: str, steps_per_call: int, unrolls=(), repeats: int = 5
                   ) -> dict:
    """``{config: ms per step}`` and the step's FLOP count for one predictor."""
    predictor, spec, data, horizon, weights = _predictor(system, name)
    optimizer = make_optimizer(5e-4, 0.01, 5e-4, "global_norm")
    params, static = partition(predictor)
    opt_state = optimizer.init(params)
    basis = parameter_basis(predictor.n_control_points, horizon - 1)
    kwargs = dict(basis=basis, dt=0.01, n_steps=horizon - 1, weights=weights, n_reg=spec.n_reg)
    n = data.states.shape[0]
    order = np.stack([np.random.default_rng(s).permutation(n)[:BATCH]
                      for s in range(steps_per_call)])
    key = jax.random.PRNGKey(0)
    out = {}

    step = make_train_step(optimizer, **kwargs)
    first = data.take(jnp.asarray(order[0]))
    t0 = time.perf_counter()
    compiled = jax.jit(lambda p, o, b, k: step(p, static, o, b, k)).lower(
        params, opt_state, first, key).compile()
    out["compile_s"] = time.perf_counter() - t0
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    out["flops"] = float(cost.get("flops", float("nan")))

    def per_call():
        p, o, k = params, opt_state, key
        for idx in order:
            k, sub = jax.random.split(k)
            p, o, m = step(p, static, o, data.take(jnp.asarray(idx)), sub)
        jax.block_until_ready(m["loss"])

    per_call()
    out["per_call"] = median_ms(per_call, repeats, warmup=1)[0] / steps_per_call

    for unroll in (1, *unrolls):
        epoch = make_train_epoch(optimizer, **kwargs, unroll=unroll)
        order_j = jnp.asarray(order)

        def whole(epoch=epoch, order_j=order_j):
            jax.block_until_ready(epoch(params, static, opt_state, data, order_j, key)[3])

        whole()
        label = "epoch" if unroll == 1 else f"epoch_unroll{unroll}"
        out[label] = median_ms(whole, repeats, warmup=1)[0] / steps_per_call
    return out


_CASES = {"pendulum": ("hyperpm", "const_l"), "drone": ("hyperpm", "res", "hyperpm_res")}


def run(systems=("pendulum", "drone"), steps_per_call: int = 20, unrolls=()) -> dict:
    peak = matmul_gflops()
    results = {"matmul_gflops": peak, "train_batch": BATCH, "steps_per_call": steps_per_call,
               "cpu_devices": len(jax.devices("cpu"))}
    for system in systems:
        for name in _CASES[system]:
            t = time_predictor(system, name, steps_per_call, unrolls)
            prefix = "train_step" if (system, name) == ("pendulum", "hyperpm") else \
                f"{system}_train_step_{name}" if system == "drone" else f"train_step_{name}"
            ms = t["epoch"]
            gflops = t["flops"] / (ms * 1e-3) / 1e9
            results.update({
                f"{prefix}_ms": ms, f"{prefix}_ms_per_call": t["per_call"],
                f"{prefix}_speedup_vs_per_call": t["per_call"] / ms,
                f"{prefix}_mflop": t["flops"] / 1e6, f"{prefix}_gflops": gflops,
                f"{prefix}_roofline_fraction": gflops / peak,
                f"{prefix}_compile_s": t["compile_s"]})
            for label, value in t.items():
                if label.startswith("epoch_unroll"):
                    results[f"{prefix}_ms_{label[len('epoch_'):]}"] = value
    if "pendulum" in systems:  # the rollout's 249 RK4 steps of a [128, 2] batch
        from hypermpc.systems.pendulum.system import PAPER as preset

        floor = scan_floor_ms(preset.horizon - 1, (BATCH, PENDULUM.nx))
        results["scan_floor_ms"] = floor
        results["train_step_over_scan_floor"] = results["train_step_ms"] / floor
        results["sin_ns_per_element"] = sin_ns_per_element(preset.horizon - 1)
    if "drone" in systems:
        results["drone_train_step_hyperpm_res_over_res"] = (
            results["drone_train_step_hyperpm_res_ms"] / results["drone_train_step_res_ms"])
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", choices=("pendulum", "drone", "all"), default="all")
    parser.add_argument("--steps-per-call", type=int, default=20)
    parser.add_argument("--unroll", default="", help="extra unroll factors, e.g. 2,4")
    args = parser.parse_args()
    systems = ("pendulum", "drone") if args.system == "all" else (args.system,)
    unrolls = tuple(int(u) for u in args.unroll.split(",") if u)
    print(json.dumps(run(systems, args.steps_per_call, unrolls)))


if __name__ == "__main__":
    main()
