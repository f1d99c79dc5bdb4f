"""Fixed-step RK4 integration of time-varying dynamics: batched, differentiable rollouts.

Parameter timing: a rollout of ``K`` steps of length ``dt`` takes parameters
sampled at the half steps ``t = j·dt/2``, ``j = 0 … 2K`` (``theta_half [2K + 1, P]``);
RK4 step ``k`` uses ``theta_half[2k]`` (start, for k1), ``theta_half[2k + 1]`` (midpoint,
for k2 and k3) and ``theta_half[2k + 2]`` (end, for k4). The control is held constant over
a step (zero-order hold). The authors' code starts step ``g`` at ``θ_{2g}``, one step ahead
of the step's own start; this clean half-step indexing has no such offset.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

__all__ = ["rk4_step", "rollout", "rollout_batch", "SplitParameters", "half_step_times"]

Dynamics = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]


def rk4_step(f: Dynamics, x, u, theta_start, theta_mid, theta_end, dt: float):
    """One classical RK4 step of ``ẋ = f(x, u, θ(t))`` with θ given at start, mid and end.

    Generic over array types: the MPC calls it on CasADi expressions, training on JAX arrays.
    """
    k1 = f(x, u, theta_start)
    k2 = f(x + 0.5 * dt * k1, u, theta_mid)
    k3 = f(x + 0.5 * dt * k2, u, theta_mid)
    k4 = f(x + dt * k3, u, theta_end)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def half_step_times(n_steps: int, dt: float):
    """Times ``j·dt/2``, ``j = 0 … 2·n_steps``, at which a rollout samples θ (seconds)."""
    return jnp.arange(2 * n_steps + 1) * (0.5 * dt)


def rollout(f: Dynamics, x0: jax.Array, controls: jax.Array, theta: jax.Array,
            dt: float, unroll: int = 1, n_steps: int | None = None) -> jax.Array:
    """Roll out time-varying dynamics with RK4 under ``lax.scan``.

    Args:
        f: ``f(x [nx], u [nu], theta [P]) -> ẋ [nx]`` for one sample (vmap for batches).
        x0: initial state ``[nx]``.
        controls: ``[K, nu]`` controls, ``controls[k]`` held over step k (extra rows are
            ignored).
        theta: ``[2K + 1, P]`` parameters at the half steps (see module docstring), or
            ``[P]`` for parameters constant over the horizon (then pass ``n_steps``; the
            constant is not copied per step, which keeps constant models cheap).
        dt: step length in seconds.
        unroll: ``lax.scan`` unroll factor (performance only).
        n_steps: number of steps ``K``; required for constant ``theta``.

    Returns:
        ``[K + 1, nx]`` states, row 0 is ``x0``.
    """
    if theta.ndim == 1:
        if n_steps is None:
            raise ValueError("rollout with constant theta [P] needs n_steps")
        xs = controls[:n_steps]

        def body_const(x, u):
            x_next = rk4_step(f, x, u, theta, theta, theta, dt)
            return x_next, x_next

        _, traj = jax.lax.scan(body_const, x0, xs, unroll=unroll)
        return jnp.concatenate([x0[None], traj], axis=0)
    steps = (theta.shape[0] - 1) // 2
    if theta.shape[0] != 2 * steps + 1:
        raise ValueError(f"theta must have 2K + 1 rows (half steps), got {theta.shape}")
    if n_steps is not None and n_steps != steps:
        raise ValueError(f"n_steps={n_steps} does not match theta's {steps} steps")
    if controls.shape[0] < steps:
        raise ValueError(
            f"need at least {steps} control rows for {steps} steps, got {controls.shape[0]}"
        )
    xs = (controls[:steps], theta[0:-1:2], theta[1::2], theta[2::2])

    def body(x, step_inputs):
        u, th0, thm, th1 = step_inputs
        x_next = rk4_step(f, x, u, th0, thm, th1, dt)
        return x_next, x_next

    _, traj = jax.lax.scan(body, x0, xs, unroll=unroll)
    return jnp.concatenate([x0[None], traj], axis=0)


class SplitParameters:
    """A parameter vector ``θ [P]`` read by a model as ``theta[i]`` / ``theta[a:b]``, whose
    entries come either from ``shared`` (the same for every window of a batch) or from
    ``rows`` (the varying parameters of one window).

    Under ``vmap`` over windows the shared entries stay unbatched, so a model that reads a
    frozen residual network's weights out of θ multiplies one matrix with the batch instead
    of one copy per window. Anything but indexing sees the assembled vector.
    """

    def __init__(self, shared: jax.Array, rows: jax.Array, varying: tuple[int, ...]):
        self.shared, self.rows = shared, rows
        self._position = {c: j for j, c in enumerate(varying)}
        self.shape = shared.shape
        self.ndim = 1
        self.dtype = jnp.result_type(shared.dtype, rows.dtype)

    def __len__(self) -> int:
        return self.shape[0]

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def __getitem__(self, index):
        if isinstance(index, slice):
            indices = range(len(self))[index]
            if not any(i in self._position for i in indices):
                return self.shared[index]
            return jnp.stack([self[i] for i in indices])
        i = int(index) + (len(self) if int(index) < 0 else 0)
        return self.rows[self._position[i]] if i in self._position else self.shared[i]

    def __jax_array__(self):
        return jnp.stack(list(self))


def _parameters(shared, rows, varying: tuple[int, ...]):
    if varying == tuple(range(shared.shape[0])):
        return rows
    return SplitParameters(shared, rows, varying)


def rollout_batch(f: Dynamics, x0: jax.Array, controls: jax.Array, shared: jax.Array,
                  rows: jax.Array | None, varying: tuple[int, ...], dt: float,
                  unroll: int = 1) -> jax.Array:
    """RK4 rollouts of a batch of windows, time-major under one ``lax.scan``.

    Args:
        f: ``f(x [nx], u [nu], theta [P]) -> ẋ`` for one sample.
        x0: ``[B, nx]`` initial states.
        controls: ``[K, B, nu]`` controls per step (time-major).
        shared: ``[P]`` parameters shared by every window and step (θ_const).
        rows: ``[2K + 1, B, V]`` the varying parameters at the half steps (see the module
            docstring), or None when nothing varies (then only ``shared`` is used).
        varying: the ``V`` parameter indices ``rows`` holds, increasing.
        dt: step length (s).
        unroll: ``lax.scan`` unroll factor (performance only).

    Returns:
        ``[B, K + 1, nx]`` states, ``[:, 0]`` is ``x0``.
    """
    varying = tuple(varying)
    if rows is None or not varying:
        step_in = (controls,)

        def step(x, u):
            return rk4_step(f, x, u, shared, shared, shared, dt)
    else:
        if rows.shape[0] != 2 * controls.shape[0] + 1:
            raise ValueError(f"rows must have 2K + 1 = {2 * controls.shape[0] + 1} half steps "
                             f"for {controls.shape[0]} control steps, got {rows.shape[0]}")
        if list(varying) != sorted(set(varying)):
            raise ValueError(f"varying must be increasing parameter indices, got {varying}")
        step_in = (controls, rows[0:-1:2], rows[1::2], rows[2::2])

        def step(x, u, r0, rm, r1):
            return rk4_step(f, x, u, _parameters(shared, r0, varying),
                            _parameters(shared, rm, varying), _parameters(shared, r1, varying),
                            dt)

    batched = jax.vmap(step)

    def body(x, inputs):
        x_next = batched(x, *inputs)
        return x_next, x_next

    _, traj = jax.lax.scan(body, x0, step_in, unroll=unroll)
    return jnp.concatenate([x0[:, None], jnp.swapaxes(traj, 0, 1)], axis=1)
