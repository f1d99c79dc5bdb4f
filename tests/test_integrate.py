"""RK4 rollouts: convergence order and gradients against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
from conftest import assert_close

from hypermpc.integrate import half_step_times, rollout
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
