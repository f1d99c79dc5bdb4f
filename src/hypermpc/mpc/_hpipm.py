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
import sys
import tempfile
import warnings
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import casadi as ca
import numpy as np

from hypermpc.mpc._compile import cache_folder, compiler, native_library
from hypermpc.mpc._linearise import build_stage_blocks
from hypermpc.mpc.ocp import OCP
from hypermpc.mpc.status import HpipmStatus

__all__ = ["HpipmOcpQP", "library", "probe", "HmProblem", "HmInfo", "StageBlocks", "QPStep",
           "HpipmInterfaceWarning", "MODES", "BOUND_CLIP", "ABI"]

MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
"""HPIPM's ``hpipm_mode`` values by the names CasADi's interface uses."""

BOUND_CLIP = 1e6
"""A one-sided box's missing side (HPIPM computes with every bound it is given; CasADi's
interface clips at its ``inf`` option, 1e6 in :data:`~hypermpc.mpc._backends.HPIPM_DEFAULTS`)."""

_SOURCE = Path(__file__).with_name("_hpipm_ocp.c")
_FLAGS = ("-O2", "-fPIC", "-shared")

ABI = 2
"""The layout version of the C interface's structs (``HM_ABI`` in ``_hpipm_ocp.c``)."""

_N_SETTINGS = 2  # the first attempt's IPM settings and the retry's
_ptr, _i32, _f64 = ctypes.c_void_p, ctypes.c_int, ctypes.c_double


class HmProblem(ctypes.Structure):
    """``hm_problem`` of ``_hpipm_ocp.c``: what the C side needs to build the QP, by name."""

    _fields_ = [("N", _i32), ("nx", _i32), ("nu", _i32), ("nv", _i32),
                ("nbx", _i32), ("idx_x", _ptr), ("x_lo", _ptr), ("x_up", _ptr),
                ("nbu", _i32), ("idx_u", _ptr), ("u_lo", _ptr), ("u_up", _ptr),
                ("ns", _i32), ("soft_x", _ptr), ("soft_from", _i32),
                ("soft_l1", _f64), ("soft_l2", _f64),
                ("mode", _i32 * _N_SETTINGS), ("iter_max", _i32 * _N_SETTINGS),
                ("N2", _i32)]


class HmInfo(ctypes.Structure):
    """``hm_info``: what one solve reports besides the step."""

    _fields_ = [("status", _i32), ("iterations", _i32), ("res_stat", _f64),
                ("res_eq", _f64), ("res_ineq", _f64), ("res_comp", _f64)]


class StageBlocks(NamedTuple):
    """The outputs of the stage-block function (``build_stage_blocks``), named."""

    gaps: np.ndarray
    jac: np.ndarray
    grad: np.ndarray
    hess: np.ndarray
    grad_n: np.ndarray
    hess_n: np.ndarray
    checksum: np.ndarray


class QPStep(NamedTuple):
    """One solve of the direct interface."""

    step: np.ndarray
    status: int
    residual: float
    iterations: int


class HpipmInterfaceWarning(RuntimeWarning):
    """The compiled interface does not match the HPIPM library found (a CasADi wheel with
    another HPIPM): the solver falls back to CasADi's HPIPM interface."""


def library() -> tuple[ctypes.CDLL | None, str]:
    """``(the compiled interface, "")`` or ``(None, why it is unavailable)``."""
    cc = compiler()
    if cc is None:
        return None, "no C compiler (or HYPERMPC_COMPILE=0)"
    return _library(cc)


def _declare(lib: ctypes.CDLL) -> None:
    lib.hm_abi.restype = _i32
    lib.hm_abi.argtypes = []
    lib.hm_problem_size.restype = ctypes.c_size_t
    lib.hm_problem_size.argtypes = []
    lib.hm_info_size.restype = ctypes.c_size_t
    lib.hm_info_size.argtypes = []
    lib.hm_create.restype = _ptr
    lib.hm_create.argtypes = [ctypes.POINTER(HmProblem)]
    lib.hm_set.restype = None
    lib.hm_set.argtypes = [_ptr] * 9
    lib.hm_solve.restype = _i32
    lib.hm_solve.argtypes = [_ptr, _i32, _ptr, ctypes.POINTER(HmInfo)]
    lib.hm_free.restype = None
    lib.hm_free.argtypes = [_ptr]


def probe(path: Path, selftest: bool = True) -> str:
    """Check a compiled interface against the declarations here; "" when it matches.

    First in this process: the layout version and the sizes of both structs, as the C side
    reports them, against :data:`ABI` and :class:`HmProblem`, :class:`HmInfo`.
    Then, once per compiled library (a marker file beside it), in a separate interpreter so
    that a mismatched HPIPM cannot take this one down: a small OCP QP through the whole
    path (``hm_create``, ``hm_set``, ``hm_solve``, HPIPM's solver and getters) against its
    solution by NumPy (``_hpipm_probe.py``). A mismatch returns why.
    """
    try:
        lib = ctypes.CDLL(str(path))
        lib.hm_abi.restype = _i32
        lib.hm_problem_size.restype = lib.hm_info_size.restype = ctypes.c_size_t
        abi, sizes = lib.hm_abi(), (lib.hm_problem_size(), lib.hm_info_size())
    except (OSError, AttributeError) as err:
        return f"the interface's entry points are missing ({err})"
    if abi != ABI:
        return f"the interface's layout version is {abi}, this hypermpc declares {ABI}"
    declared = (ctypes.sizeof(HmProblem), ctypes.sizeof(HmInfo))
    if sizes != declared:
        return (f"the C structs are {sizes[0]} and {sizes[1]} bytes, the declarations "
                f"{declared[0]} and {declared[1]}")
    if not selftest:
        return ""
    marker = Path(f"{path}.probed")
    if marker.exists():
        return ""
    try:
        run = subprocess.run([sys.executable, "-m", "hypermpc.mpc._hpipm_probe", str(path)],
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError) as err:
        return f"the self-test could not run ({err})"
    if run.returncode != 0:
        last = (run.stdout + run.stderr).strip().splitlines()
        return (f"the self-test against HPIPM failed (exit {run.returncode}: "
                f"{last[-1] if last else 'no output'})")
    marker.write_text("ok\n")
    return ""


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
    except (OSError, subprocess.SubprocessError) as err:
        return None, f"building the HPIPM interface failed: {err}"
    mismatch = probe(target)
    if mismatch:
        why = f"the HPIPM interface does not match {wheel}: {mismatch}"
        warnings.warn(f"{why}; using CasADi's HPIPM interface instead (slower, same steps). "
                      "Please report it with your casadi version.", HpipmInterfaceWarning,
                      stacklevel=2)
        return None, why
    lib = ctypes.CDLL(str(target))
    _declare(lib)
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
                  "soft": np.asarray(ocp.soft_states, dtype=np.int32)}
        self._keep = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
        a = {k: v.ctypes.data for k, v in self._keep.items()}
        self.cond_n = 0 if cond_n is None or cond_n >= n else int(cond_n)
        problem = HmProblem(
            N=n, nx=nx, nu=nu, nv=nu + ns, nbx=len(idx_x), idx_x=a["idx_x"], x_lo=a["x_lo"],
            x_up=a["x_up"], nbu=len(idx_u), idx_u=a["idx_u"], u_lo=a["u_lo"], u_up=a["u_up"],
            ns=ns, soft_x=a["soft"], soft_from=max(1, ocp.soft_from_node),
            soft_l1=float(ocp.soft_l1), soft_l2=float(ocp.soft_l2),
            mode=(_i32 * 2)(*[MODES[m] for m, _ in settings]),
            iter_max=(_i32 * 2)(*[int(i) for _, i in settings]), N2=self.cond_n)
        self._problem = problem
        self._create()
        self.info = HmInfo()
        self.renewals = 0

    def _create(self) -> None:
        """A fresh C-side QP and workspaces (the old ones are freed with their finalizer)."""
        handle = self.lib.hm_create(ctypes.byref(self._problem))
        if not handle:
            raise MemoryError("HPIPM: out of memory building the QP")
        self._handle = handle
        self._finalizer = _Finalizer(self.lib, handle)

    def linearise(self, z: np.ndarray) -> bool:
        """Evaluate the stage blocks at ``z = [w, x0, θ, x_ref]``; False if not finite."""
        self.stage = StageBlocks(*self.blocks(z))
        return bool(np.isfinite(self.stage.checksum[0, 0]))

    def step(self, w: np.ndarray, x0: np.ndarray, which: int) -> QPStep:
        """One QP at the last :meth:`linearise`, with the first settings (``which`` 0) or
        the retry's (1).

        The residual (0 when HPIPM converged) is the largest of HPIPM's stationarity
        residual over ``max(1, ‖gradient‖∞)`` and its equality, inequality and
        complementarity residuals.
        """
        b = self.stage
        w = np.ascontiguousarray(w, dtype=float)
        x0 = np.ascontiguousarray(x0, dtype=float)
        self.lib.hm_set(self._handle, b.gaps.ctypes.data, b.jac.ctypes.data,
                        b.grad.ctypes.data, b.hess.ctypes.data, b.grad_n.ctypes.data,
                        b.hess_n.ctypes.data, w.ctypes.data, x0.ctypes.data)
        step = np.empty(self.n_w)
        info = self.info
        status = self.lib.hm_solve(self._handle, which, step.ctypes.data, ctypes.byref(info))
        if status == 0:  # converged: its residual is not needed
            return QPStep(step, 0, 0.0, info.iterations)
        if status == HpipmStatus.NAN_SOL or not np.isfinite(step).all():
            # a QP that ended in NaN leaves HPIPM's memory unusable: every later QP on it
            # failed with NaN too (seen in the race), so the next one gets fresh memory
            self._create()
            self.renewals += 1
        scale = max(1.0, float(np.max(np.abs(b.grad), initial=0.0)),
                    float(np.max(np.abs(b.grad_n), initial=0.0)))
        residual = max(info.res_stat / scale, info.res_eq, info.res_ineq, info.res_comp)
        return QPStep(step, int(status), float(residual) if np.isfinite(residual) else np.inf,
                      info.iterations)


class _Finalizer:
    """Frees the C side's memory with the solver."""

    def __init__(self, lib, handle):
        self.lib, self.handle = lib, handle

    def __del__(self):
        if self.handle:
            self.lib.hm_free(self.handle)
            self.handle = None
