"""Shared test settings: float64 JAX for tight tolerances, one closeness helper."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)


def assert_close(actual, expected, *, atol=0.0, rtol=1e-10, what=""):
    """The one helper for close-enough comparisons in this suite."""
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), atol=atol, rtol=rtol,
                               err_msg=what)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
