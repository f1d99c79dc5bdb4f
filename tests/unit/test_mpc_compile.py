"""The QP linearisation from compiled stage functions equals the whole-horizon SX one."""

import casadi as ca
import numpy as np
import pytest

from hypermpc.models import QUADROTOR
from hypermpc.mpc import OCP
from hypermpc.mpc._compile import compiler
from hypermpc.mpc._linearise import build_linearisation
from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig

needs_compiler = pytest.mark.skipif(compiler() is None, reason="no C compiler")


def _drone_ocp(n=12):
    q = np.diag([100, 100, 100, 10, 10, 10, 10, 1e-3, 1e-3, 1e-3, 1, 1, 1.0])
    return OCP(QUADROTOR, n, 0.01, stage_cost=lambda x, u, r: ca.bilin(q, x - r, x - r)
               + 0.01 * ca.sumsqr(u - 4.5), terminal_cost=lambda x, r: ca.bilin(q, x - r, x - r),
               u_lower=[0] * 4, u_upper=[13] * 4, stage_parameters=True)


@needs_compiler
@pytest.mark.parametrize("make", [lambda: SwingUp(SwingUpConfig(n_nodes=9)).ocp(), _drone_ocp],
                         ids=["pendulum_soft_bound", "quadrotor"])
def test_compiled_and_virtual_machine_linearisations_agree_exactly(make, tmp_path, monkeypatch,
                                                                   rng):
    monkeypatch.setenv("HYPERMPC_CACHE", str(tmp_path))
    ocp = make()
    fast, h_fast, a_fast = build_linearisation(ocp, 1e-6, compile=True)
    slow, h_slow, a_slow = build_linearisation(ocp, 1e-6, compile=False)
    assert fast.compiled and not slow.compiled
    libraries = sorted(p.name for p in tmp_path.glob("*.so"))
    assert libraries  # compiled into the cache …
    again, _, _ = build_linearisation(ocp, 1e-6, compile=True)
    assert sorted(p.name for p in tmp_path.glob("*.so")) == libraries  # … and reused
    for _ in range(3):
        z = rng.normal(size=fast.function.size1_in(0))
        *blocks_fast, sum_fast = fast(z)
        *blocks_slow, sum_slow = slow(z)
        for a, b in zip(blocks_fast, blocks_slow, strict=True):
            assert np.array_equal(ca.DM(a).full(), ca.DM(b).full())  # same bits, any pattern
        # the checksum only tells finite from not (the compiled one leaves out constants)
        assert np.isfinite(float(sum_fast)) and np.isfinite(float(sum_slow))
        poisoned = z.copy()
        poisoned[0] = np.nan
        assert not np.isfinite(float(fast(poisoned)[-1]))
        assert not np.isfinite(float(slow(poisoned)[-1]))
        for a, b in zip(again(z), fast(z), strict=True):
            assert np.array_equal(ca.DM(a).full(), ca.DM(b).full())


def test_without_a_compiler_the_virtual_machine_is_used(monkeypatch):
    monkeypatch.setenv("HYPERMPC_COMPILE", "0")
    lin, _, _ = build_linearisation(_drone_ocp(3), compile=True)
    assert not lin.compiled
