"""Shared test settings: float64 JAX for tight tolerances, one closeness helper."""

import jax
import numpy as np
import pytest
from hypothesis import settings

jax.config.update("jax_enable_x64", True)
# Property tests draw the same examples on every run: CI results do not depend on luck.
settings.register_profile("hypermpc", derandomize=True, deadline=None)
settings.load_profile("hypermpc")


def assert_close(actual, expected, *, atol=0.0, rtol=1e-10, what=""):
    """The one helper for close-enough comparisons in this suite."""
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), atol=atol, rtol=rtol,
                               err_msg=what)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
