"""One definition per model: JAX and CasADi must agree (SPEC §3)."""

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

from hypermpc.models import PENDULUM, PENDULUM_MPC, Parameter
from hypermpc.models.residual import ResidualSpec, residual_model

RESIDUAL = residual_model(PENDULUM, [0.9, 0.55, 0.1, 0.01, 1.1],
                          ResidualSpec(hidden=(16,), outputs=(1,), state_scale=(1.0, 20.0),
                                       control_scale=(1.0,), init_scale=1.0))


@pytest.mark.parametrize("model", [PENDULUM, PENDULUM_MPC, RESIDUAL], ids=lambda m: m.name)
def test_jax_and_casadi_agree_in_float64(model, rng):
    f_ca = model.casadi_function()
    for _ in range(50):
        x = rng.normal(size=model.nx) * 3
        u = rng.normal(size=model.nu)
        theta = model.nominal * rng.uniform(0.3, 2.0, size=model.n_params)
        jax_val = np.asarray(model.f_jax(jnp.asarray(x), jnp.asarray(u), jnp.asarray(theta)))
        ca_val = np.asarray(f_ca(x, u, theta)).ravel()
        assert_close(jax_val, ca_val, rtol=1e-10, atol=1e-10)


def test_pendulum_equation_values():
    # q = π/2 (horizontal), no motion, no torque: ddq = (3g / 2l) sin(q - π) = -3g/(2l).
    theta = jnp.array([1.0, 0.5, 0.0, 0.0, 1.0])
    ddq = PENDULUM.f_jax(jnp.array([np.pi / 2, 0.0]), jnp.array([0.0]), theta)[1]
    assert_close(ddq, -3 * 9.81 / (2 * 0.5))
    # hanging down, torque 1, gear ratio 0.5: ddq = 3 gr τ / (m l²)
    theta = jnp.array([2.0, 0.5, 0.0, 0.0, 0.5])
    ddq = PENDULUM.f_jax(jnp.array([0.0, 0.0]), jnp.array([1.0]), theta)[1]
    assert_close(ddq, 3 * 0.5 / (2.0 * 0.25))


def test_mpc_variant_shares_the_acceleration(rng):
    x = rng.normal(size=3)
    theta = PENDULUM.nominal
    full = PENDULUM_MPC.f_jax(jnp.asarray(x), jnp.array([0.7]), jnp.asarray(theta))
    base = PENDULUM.f_jax(jnp.asarray(x[:2]), jnp.asarray(x[2:]), jnp.asarray(theta))
    assert_close(full[:2], base)
    assert_close(full[2], 0.7)


def test_residual_model_adds_network_output_only_to_acceleration(rng):
    x, u = rng.normal(size=2), rng.normal(size=1)
    theta = RESIDUAL.nominal
    res = RESIDUAL.f_jax(jnp.asarray(x), jnp.asarray(u), jnp.asarray(theta))
    base = PENDULUM.f_jax(jnp.asarray(x), jnp.asarray(u), jnp.asarray(theta[:5]))
    assert_close(res[0], base[0])
    assert abs(float(res[1] - base[1])) > 1e-6  # the network contributes
    assert not RESIDUAL.learnable_mask[:5].any() and RESIDUAL.learnable_mask[5:].all()


def test_model_metadata():
    assert PENDULUM.state_names == ("q", "dq")
    assert PENDULUM_MPC.state_names == ("q", "dq", "tau")
    assert PENDULUM.parameter_names == ("m", "l", "b", "f", "gr")
    assert PENDULUM.positive_mask.all()
    assert PENDULUM.states[0].angle and PENDULUM.states[0].unit == "rad"
    with pytest.raises(ValueError, match="expected 5 values"):
        PENDULUM.check_theta([1.0, 2.0])
    with pytest.raises(ValueError, match="positive"):
        Parameter("m", "kg", -1.0, positive=True)
