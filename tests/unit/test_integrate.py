"""RK4 rollouts: convergence order and gradients against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
from conftest import assert_close

from hypermpc.integrate import SplitParameters, half_step_times, rollout, rollout_batch
from hypermpc.models import PENDULUM


def _decay(x, u, theta):
    # ẋ = θ(t) x + u with θ(t) = cos t: x(t) = x0 exp(sin t) for u = 0.
    return theta[0] * x + u


def test_rk4_fourth_order_convergence_with_time_varying_parameters():
    t_end, x0 = 2.0, jnp.array([1.3])
    steps = np.array([10, 20, 40, 80, 160])
    errors = []
    for k in steps:
        dt = t_end / k
        theta = jnp.cos(half_step_times(k, dt))[:, None]
        traj = rollout(_decay, x0, jnp.zeros((k, 1)), theta, dt)
        errors.append(abs(float(traj[-1, 0]) - 1.3 * np.exp(np.sin(t_end))))
    slope = np.polyfit(np.log(t_end / steps), np.log(errors), 1)[0]
    assert 3.8 < slope < 4.2, (slope, errors)


def test_rollout_shapes_and_initial_state():
    k, dt = 7, 0.01
    theta = jnp.tile(jnp.asarray(PENDULUM.nominal), (2 * k + 1, 1))
    traj = rollout(PENDULUM.f_jax, jnp.array([0.3, -1.0]), jnp.zeros((k + 3, 1)), theta, dt)
    assert traj.shape == (k + 1, 2)
    assert_close(traj[0], [0.3, -1.0])


def test_rollout_gradient_matches_central_differences():
    k, dt = 40, 0.01
    rng = np.random.default_rng(0)
    u = jnp.asarray(rng.uniform(-1, 1, (k, 1)))
    target = jnp.asarray(rng.normal(size=(k + 1, 2)))
    x0 = jnp.array([0.4, 1.0])
    theta0 = jnp.asarray(np.tile(PENDULUM.nominal, (2 * k + 1, 1))
                         * rng.uniform(0.8, 1.2, (2 * k + 1, 5)))

    def loss(theta, x0):
        traj = rollout(PENDULUM.f_jax, x0, u, theta, dt)
        return jnp.mean((traj - target) ** 2)

    g_theta, g_x0 = jax.grad(loss, argnums=(0, 1))(theta0, x0)
    eps = 1e-6
    for idx in [(0, 0), (3, 4), (17, 1), (40, 2), (80, 4)]:
        e = jnp.zeros_like(theta0).at[idx].set(eps)
        fd = (loss(theta0 + e, x0) - loss(theta0 - e, x0)) / (2 * eps)
        assert_close(g_theta[idx], fd, rtol=1e-6, atol=1e-9, what=str(idx))
    for i in range(2):
        e = jnp.zeros(2).at[i].set(eps)
        fd = (loss(theta0, x0 + e) - loss(theta0, x0 - e)) / (2 * eps)
        assert_close(g_x0[i], fd, rtol=1e-6, atol=1e-11)


def test_rollout_gradient_under_vmap_matches_single():
    k, dt = 10, 0.01
    theta = jnp.tile(jnp.asarray(PENDULUM.nominal), (2 * k + 1, 1))
    x0s = jnp.array([[0.1, 0.0], [1.0, -2.0], [3.0, 5.0]])
    u = jnp.ones((k, 1)) * 0.3

    def final_q(x0, th):
        return rollout(PENDULUM.f_jax, x0, u, th, dt)[-1, 0]

    batched = jax.vmap(jax.grad(final_q, argnums=1), in_axes=(0, None))(x0s, theta)
    for i in range(3):
        assert_close(batched[i], jax.grad(final_q, argnums=1)(x0s[i], theta), rtol=1e-12)


def _mixed_case(rng, b=4, k=12):
    """A residual-like model: θ = [a (varies), w0, w1 (shared weights)]."""

    def f(x, u, theta):
        w = theta[1:3]  # a slice of shared entries: must stay unbatched under vmap
        return jnp.stack([x[1], -theta[0] * x[0] + w[0] * jnp.tanh(x[1]) + w[1] * u[0]])

    x0 = jnp.asarray(rng.normal(size=(b, 2)))
    controls = jnp.asarray(rng.uniform(-1, 1, (k, b, 1)))
    shared = jnp.asarray([9.0, 0.3, 0.7])
    rows = jnp.asarray(rng.uniform(5, 10, (2 * k + 1, b, 1)))
    return f, x0, controls, shared, rows


def test_rollout_batch_equals_per_window_rollouts_with_shared_and_varying_parameters(rng):
    f, x0, controls, shared, rows = _mixed_case(rng)
    out = rollout_batch(f, x0, controls, shared, rows, (0,), 0.01)
    for i in range(x0.shape[0]):
        theta = jnp.concatenate([rows[:, i], jnp.broadcast_to(shared[1:], (rows.shape[0], 2))],
                                axis=1)
        assert_close(out[i], rollout(f, x0[i], controls[:, i], theta, 0.01), rtol=1e-13)
    constant = rollout_batch(f, x0, controls, shared, None, (), 0.01)
    for i in range(x0.shape[0]):
        assert_close(constant[i], rollout(f, x0[i], controls[:, i], shared, 0.01,
                                          n_steps=controls.shape[0]), rtol=1e-13)


def test_rollout_batch_gradients_equal_the_per_window_gradients(rng):
    f, x0, controls, shared, rows = _mixed_case(rng)

    def batched(shared, rows):
        return jnp.sum(rollout_batch(f, x0, controls, shared, rows, (0,), 0.01) ** 2)

    def per_window(shared, rows):
        total = 0.0
        for i in range(x0.shape[0]):
            theta = jnp.concatenate([rows[:, i], jnp.broadcast_to(shared[1:], (rows.shape[0],
                                                                               2))], axis=1)
            total = total + jnp.sum(rollout(f, x0[i], controls[:, i], theta, 0.01) ** 2)
        return total

    for a, b in zip(jax.grad(batched, argnums=(0, 1))(shared, rows),
                    jax.grad(per_window, argnums=(0, 1))(shared, rows), strict=True):
        assert_close(a, b, rtol=1e-11, atol=1e-14)


def test_shared_parameters_stay_unbatched_under_vmap(rng):
    b = 4
    shared = jnp.asarray([2.0, 0.1, 0.2, 0.3, 0.4])  # θ = [rate (varies), W (2 × 2, shared)]
    rows = jnp.asarray(rng.uniform(1, 2, (b, 1)))
    x = jnp.asarray(rng.normal(size=(b, 2)))

    def f(x, theta):
        weights = theta[1:5].reshape(2, 2)
        return -theta[0] * x + weights @ jnp.tanh(x)

    def with_view(x, r):
        return f(x, SplitParameters(shared, r, (0,)))

    def assembled(x, r):
        return f(x, jnp.concatenate([r, shared[1:]]))

    view = SplitParameters(shared, rows[0], (0,))
    assert_close(jnp.asarray(view), jnp.concatenate([rows[0], shared[1:]]), rtol=0)
    assert len(view) == 5 and [float(v) for v in view][1:] == [0.1, 0.2, 0.3, 0.4]
    assert_close(jax.vmap(with_view)(x, rows), jax.vmap(assembled)(x, rows), rtol=1e-15)
    # the weights stay one [2, 2] matrix for the whole batch, not one copy per window
    assert f"f64[{b},2,2]" not in str(jax.make_jaxpr(jax.vmap(with_view))(x, rows))
    assert f"f64[{b},2,2]" in str(jax.make_jaxpr(jax.vmap(assembled))(x, rows))
