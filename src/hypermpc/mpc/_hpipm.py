"""HPIPM's OCP QP solver called directly, with native soft bounds and partial condensing.

CasADi's ``conic("hpipm")`` takes the QP as sparse matrices of the whole horizon and finds
the stage blocks in them on every call; it has no soft constraints (a soft box becomes a
slack control and two general rows per stage) and no condensing (HPIPM's Riccati recursion
then runs over every one of N small stages). Here:

- the linearisation's stage blocks (:func:`~hypermpc.mpc._linearise.build_stage_blocks`,
  generated as C and compiled whole) are written straight into preallocated arrays,
- one C call (``_hpipm_ocp.c``) sets HPIPM's QP from them — node 0 eliminated (its state is
  the measurement), the soft box as HPIPM's own soft constraint (slacks with
  ``Z = 2·soft_l2``, ``z = soft_l1``), boxes on the finite bounds only,
- one C call solves it, optionally on a partially condensed QP of ``cond_n`` stages (as
  acados does), and writes the step of the decision vector.

The C side is compiled once and cached like the linearisation, against the ``libhpipm``
that ships in CasADi's wheel; no other package is needed. :func:`library` says whether it
can be used here; the solver falls back to CasADi's HPIPM interface when it cannot.
Measurements: ``benchmarks/README.md``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from hypermpc.mpc._compile import cache_folder, compiler, native_library
from hypermpc.mpc._linearise import build_stage_blocks
from hypermpc.mpc.ocp import OCP

__all__ = ["HpipmOcpQP", "library", "MODES", "BOUND_CLIP"]

MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
"""HPIPM's ``hpipm_mode`` values by the names CasADi's interface uses."""

BOUND_CLIP = 1e6
"""A one-sided box's missing side (HPIPM computes with every bound it is given; CasADi's
interface clips at its ``inf`` option, 1e6 in :data:`~hypermpc.mpc._backends.HPIPM_DEFAULTS`)."""

_SOURCE = Path(__file__).with_name("_hpipm_ocp.c")
_FLAGS = ("-O2", "-fPIC", "-shared")


def library() -> tuple[ctypes.CDLL | None, str]:
    """``(the compiled interface, "")`` or ``(None, why it is unavailable)``."""
    cc = compiler()
    if cc is None:
        return None, "no C compiler (or HYPERMPC_COMPILE=0)"
    return _library(cc)


@lru_cache(maxsize=4)
def _library(cc: str) -> tuple[ctypes.CDLL | None, str]:
    wheel = Path(ca.__file__).resolve().parent
    if not any(wheel.glob("libhpipm.so*")):
        return None, f"no libhpipm in CasADi's wheel at {wheel}"
    try:
        code = _SOURCE.read_bytes()
    except OSError as err:
        return None, f"the interface's C source is missing ({err}); reinstall hypermpc"
    digest = hashlib.sha256(code + str(wheel).encode() + " ".join(_FLAGS).encode()
                            ).hexdigest()[:20]
    folder = cache_folder()
    target = folder / f"hypermpc_hpipm_ocp_{digest}.so"
    try:
        if not target.exists():
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
                built = Path(tmp) / target.name
                subprocess.run([cc, *_FLAGS, str(_SOURCE), "-o", str(built), f"-L{wheel}",
                                "-lhpipm", "-lm", f"-Wl,-rpath,{wheel}"],
                               check=True, capture_output=True, timeout=300)
                os.replace(built, target)  # atomic: a concurrent build loads either copy
        lib = ctypes.CDLL(str(target))
    except (OSError, subprocess.SubprocessError) as err:
        return None, f"building the HPIPM interface failed: {err}"
    ptr, i32, f64 = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    lib.hm_create.restype = ptr
    lib.hm_create.argtypes = [i32, i32, i32, i32, i32, ptr, ptr, ptr, i32, ptr, ptr, ptr,
                              i32, ptr, i32, f64, f64, ptr, ptr, i32]
    lib.hm_set.restype = None
    lib.hm_set.argtypes = [ptr] * 9
    lib.hm_solve.restype = i32
    lib.hm_solve.argtypes = [ptr, i32, ptr, ptr]
    lib.hm_free.restype = None
    lib.hm_free.argtypes = [ptr]
    return lib, ""


class _NativeFunction:
    """A CasADi function's generated C code called through ``ctypes`` into fixed arrays.

    CasADi's Python call returns new ``DM`` objects, and turning them into NumPy arrays
    costs more than evaluating the stage blocks; here every output is written into the
    same preallocated array (column-major, dense) on each call.
    """

    def __init__(self, fn: ca.Function, path: Path):
        self.lib = ctypes.CDLL(str(path))
        name = fn.name()
        integer = ctypes.c_longlong  # casadi_int
        sizes = [integer() for _ in range(4)]
        work = getattr(self.lib, f"{name}_work")
        work.restype = ctypes.c_int
        work.argtypes = [ctypes.POINTER(integer)] * 4
        if work(*sizes):
            raise RuntimeError(f"{name}: its work sizes are unavailable")
        n_arg, n_res, n_iw, n_w = (max(1, s.value) for s in sizes)
        self.outputs = [np.zeros(fn.size_out(i)[::-1]) for i in range(fn.n_out())]
        self._arg = (ctypes.c_void_p * n_arg)()
        self._res = (ctypes.c_void_p * n_res)()
        for i, out in enumerate(self.outputs):
            self._res[i] = out.ctypes.data
        self._iw = (integer * n_iw)()
        self._w = np.zeros(n_w)
        self._call = getattr(self.lib, name)
        self._call.restype = ctypes.c_int
        self._call.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                               ctypes.c_void_p, ctypes.c_int]

    def __call__(self, z: np.ndarray) -> list[np.ndarray]:
        """Evaluate at ``z`` (float64, contiguous); the outputs, transposed (row-major views
        of the column-major results)."""
        self._arg[0] = z.ctypes.data
        if self._call(self._arg, self._res, self._iw, self._w.ctypes.data, 0):
            raise RuntimeError("the stage blocks' evaluation failed")
        return self.outputs


class HpipmOcpQP:
    """The Gauss–Newton QP of ``ocp`` in HPIPM, built once; :meth:`step` per QP.

    Args:
        ocp: the OCP (its boxes and soft bounds give the QP's constraints).
        settings: ``[(mode, iter_max)]`` for the first attempt and the retry (``mode`` a
            key of :data:`MODES`).
        cond_n: partial condensing to this many stages (None or ``>= N``: none).
        regularisation: added to the Gauss–Newton Hessian's diagonal.

    Raises:
        RuntimeError: the interface or the stage blocks cannot be compiled here.
    """

    def __init__(self, ocp: OCP, settings: list[tuple[str, int]], cond_n: int | None = None,
                 regularisation: float = 0.0):
        lib, why = library()
        if lib is None:
            raise RuntimeError(f"HPIPM's direct interface is unavailable: {why}")
        if len(settings) != 2:
            raise ValueError("settings: the first attempt's and the retry's (mode, iter_max)")
        for mode, iter_max in settings:
            if mode not in MODES:
                raise ValueError(f"HPIPM mode {mode!r}: choose from {sorted(MODES)}")
            if int(iter_max) < 1:
                raise ValueError(f"HPIPM iter_max must be >= 1, got {iter_max}")
        if cond_n is not None and (isinstance(cond_n, bool) or int(cond_n) != cond_n
                                   or cond_n < 1):
            raise ValueError(f"cond_n must be a number of stages >= 1 (None: no "
                             f"condensing), got {cond_n!r}")
        blocks = build_stage_blocks(ocp, regularisation)
        path = native_library(blocks)
        if path is None:
            raise RuntimeError("HPIPM's direct interface: the stage blocks could not be "
                               "compiled")
        self.blocks = _NativeFunction(blocks, path)
        self.lib = lib
        n, nx, nu, ns = ocp.n_nodes, ocp.nx, ocp.nu, ocp.n_soft
        self.n_w = ocp.transcription.w.shape[0]
        idx_x = np.flatnonzero(np.isfinite(ocp.x_lower) | np.isfinite(ocp.x_upper))
        idx_u = np.flatnonzero(np.isfinite(ocp.u_lower) | np.isfinite(ocp.u_upper))

        def clip(v):
            return np.ascontiguousarray(np.clip(v, -BOUND_CLIP, BOUND_CLIP), dtype=float)

        arrays = {"idx_x": idx_x.astype(np.int32), "x_lo": clip(ocp.x_lower[idx_x]),
                  "x_up": clip(ocp.x_upper[idx_x]), "idx_u": idx_u.astype(np.int32),
                  "u_lo": clip(ocp.u_lower[idx_u]), "u_up": clip(ocp.u_upper[idx_u]),
                  "soft": np.asarray(ocp.soft_states, dtype=np.int32),
                  "mode": np.array([MODES[m] for m, _ in settings], dtype=np.int32),
                  "iter_max": np.array([int(i) for _, i in settings], dtype=np.int32)}
        self._keep = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
        a = {k: v.ctypes.data for k, v in self._keep.items()}
        self.cond_n = 0 if cond_n is None or cond_n >= n else int(cond_n)
        handle = lib.hm_create(n, nx, nu, nu + ns, len(idx_x), a["idx_x"], a["x_lo"],
                               a["x_up"], len(idx_u), a["idx_u"], a["u_lo"], a["u_up"], ns,
                               a["soft"], max(1, ocp.soft_from_node), float(ocp.soft_l1),
                               float(ocp.soft_l2), a["mode"], a["iter_max"], self.cond_n)
        if not handle:
            raise MemoryError("HPIPM: out of memory building the QP")
        self._handle = handle
        self._finalizer = _Finalizer(lib, handle)
        self.info = np.zeros(5)

    def linearise(self, z: np.ndarray) -> bool:
        """Evaluate the stage blocks at ``z = [w, x0, θ, x_ref]``; False if not finite."""
        outputs = self.blocks(z)
        return bool(np.isfinite(outputs[6][0, 0]))

    def step(self, w: np.ndarray, x0: np.ndarray, which: int) -> tuple[np.ndarray, int, float]:
        """One QP at the last :meth:`linearise`: ``(Δw, HPIPM status, relative residual)``.

        ``which`` 0 solves with the first settings, 1 with the retry's. The residual is the
        largest of HPIPM's stationarity residual over ``max(1, ‖gradient‖∞)`` and its
        equality, inequality and complementarity residuals.
        """
        gaps, jac, grad, hess, grad_n, hess_n, _ = self.blocks.outputs
        w = np.ascontiguousarray(w, dtype=float)
        x0 = np.ascontiguousarray(x0, dtype=float)
        self.lib.hm_set(self._handle, gaps.ctypes.data, jac.ctypes.data, grad.ctypes.data,
                        hess.ctypes.data, grad_n.ctypes.data, hess_n.ctypes.data,
                        w.ctypes.data, x0.ctypes.data)
        step = np.empty(self.n_w)
        status = self.lib.hm_solve(self._handle, which, step.ctypes.data, self.info.ctypes.data)
        if status == 0:  # converged: its residual is not needed
            return step, 0, 0.0
        _, res_stat, res_eq, res_ineq, res_comp = self.info
        scale = max(1.0, float(np.max(np.abs(grad), initial=0.0)),
                    float(np.max(np.abs(grad_n), initial=0.0)))
        residual = max(res_stat / scale, res_eq, res_ineq, res_comp)
        return step, int(status), float(residual) if np.isfinite(residual) else np.inf


class _Finalizer:
    """Frees the C side's memory with the solver."""

    def __init__(self, lib, handle):
        self.lib, self.handle = lib, handle

    def __del__(self):
        if self.handle:
            self.lib.hm_free(self.handle)
            self.handle = None
