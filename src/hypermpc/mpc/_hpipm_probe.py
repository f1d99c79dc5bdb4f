"""The direct HPIPM interface's self-test, run once per compiled library in its own process.

``python -m hypermpc.mpc._hpipm_probe LIBRARY`` sets a small OCP QP — three stages, one
state, one control, no bounds, so its solution is that of one linear KKT system — through
the whole path the solver uses (``hm_create``, ``hm_set``, ``hm_solve``: HPIPM's setters,
its interior point and its getters, with the declarations of :mod:`hypermpc.mpc._hpipm`)
and compares the step with NumPy's solution of the same KKT system. Exit 0 when they agree;
1 with the reason when they do not. A library whose HPIPM functions do not have the
prototypes declared in ``_hpipm_ocp.c`` gives a wrong step or crashes this process, not the
caller's (:func:`hypermpc.mpc._hpipm.probe`).
"""

from __future__ import annotations

import ctypes
import sys

import numpy as np

A, B = 0.9, 0.5
"""The dynamics of the step: ``Δx_{k+1} = gap_k + A Δx_k + B Δu_k``."""
Q, R, Q_N = 2.0, 1.0, 3.0
GRAD_X, GRAD_U, GRAD_N = (0.1, -0.2, 0.3), (0.05, 0.0, -0.1), 0.2
GAPS = (0.01, -0.02, 0.03)
X0 = 0.7
N = 3


def expected_step() -> np.ndarray:
    """The step ``Δw = [Δx_0, Δu_0, Δx_1, Δu_1, Δx_2, Δu_2, Δx_3]`` from the KKT system
    (``Δx_0 = x0 − w_0`` with ``w = 0``)."""
    n = 2 * N + 1
    hess = np.diag([Q, R] * N + [Q_N])
    grad = np.array([v for k in range(N) for v in (GRAD_X[k], GRAD_U[k])] + [GRAD_N])
    rows, rhs = [], []
    first = np.zeros(n)
    first[0] = 1.0
    rows.append(first)
    rhs.append(X0)
    for k in range(N):  # Δx_{k+1} − A Δx_k − B Δu_k = gap_k
        row = np.zeros(n)
        row[2 * k + 2], row[2 * k], row[2 * k + 1] = 1.0, -A, -B
        rows.append(row)
        rhs.append(GAPS[k])
    eq = np.array(rows)
    kkt = np.block([[hess, eq.T], [eq, np.zeros((len(rows), len(rows)))]])
    return np.linalg.solve(kkt, np.concatenate([-grad, rhs]))[:n]


def solve(path: str) -> np.ndarray:
    """The same QP through the compiled interface at ``path``."""
    from hypermpc.mpc._hpipm import HmInfo, HmProblem, _declare

    lib = ctypes.CDLL(path)
    _declare(lib)
    m = 2  # nx + nv
    empty_i, empty_d = np.zeros(1, dtype=np.int32), np.zeros(1)
    problem = HmProblem(N=N, nx=1, nu=1, nv=1, nbx=0, idx_x=empty_i.ctypes.data,
                        x_lo=empty_d.ctypes.data, x_up=empty_d.ctypes.data, nbu=0,
                        idx_u=empty_i.ctypes.data, u_lo=empty_d.ctypes.data,
                        u_up=empty_d.ctypes.data, ns=0, soft_x=empty_i.ctypes.data,
                        soft_from=1, soft_l1=0.0, soft_l2=0.0,
                        mode=(ctypes.c_int * 2)(1, 3), iter_max=(ctypes.c_int * 2)(50, 100),
                        N2=0)
    handle = lib.hm_create(ctypes.byref(problem))
    if not handle:
        raise RuntimeError("hm_create returned NULL")
    try:
        gaps = np.array(GAPS)
        jac = np.tile([A, B], N)  # per stage the column-major [A | B] of nx × m
        grad = np.array([v for k in range(N) for v in (GRAD_X[k], GRAD_U[k])])
        hess = np.tile(np.array([[Q, 0.0], [0.0, R]]).ravel(order="F"), N)
        grad_n, hess_n = np.array([GRAD_N]), np.array([Q_N])
        w, x0 = np.zeros(N * m + 1), np.array([X0])
        lib.hm_set(handle, gaps.ctypes.data, jac.ctypes.data, grad.ctypes.data,
                   hess.ctypes.data, grad_n.ctypes.data, hess_n.ctypes.data, w.ctypes.data,
                   x0.ctypes.data)
        step, info = np.full(N * m + 1, np.nan), HmInfo()
        status = lib.hm_solve(handle, 0, step.ctypes.data, ctypes.byref(info))
        if status != 0 or info.status != 0:
            raise RuntimeError(f"HPIPM status {status} (info {info.status}) on a QP it must "
                               "solve")
        return step
    finally:
        lib.hm_free(handle)


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m hypermpc.mpc._hpipm_probe LIBRARY", file=sys.stderr)
        return 2
    try:
        got = solve(argv[0])
    except (OSError, AttributeError, RuntimeError) as err:
        print(f"self-test failed: {err}")
        return 1
    want = expected_step()
    error = float(np.max(np.abs(got - want)))
    if not error <= 1e-8:
        print(f"self-test failed: the step differs from the KKT solution by {error:.2e}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
