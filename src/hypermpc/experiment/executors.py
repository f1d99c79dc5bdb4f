"""Where the job pool's jobs run: worker processes on this machine (the default) or Ray tasks
on a cluster (``pip install "hypermpc[ray]"``, ``--executor ray [--address ADDR]``).

An executor runs one job at a time per call of :meth:`Executor.submit` and returns a
:class:`concurrent.futures.Future` of ``(result, seconds)``; the :class:`~hypermpc.experiment.
jobs.JobPool` decides what to submit when (dependencies, the longest chain first) and how
many jobs run at once (:attr:`Executor.slots`). A job reads and writes files by the paths in
its arguments, so on a cluster every node must see the output folder at the same path
(shared storage); the job's return value travels back to the driver.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable
from typing import Any, Protocol

from hypermpc.errors import ConfigError, UserError

__all__ = ["default_workers", "Executor", "ProcessExecutor", "RayExecutor", "ExecutorUnavailable",
           "make_executor", "EXECUTORS", "run_timed"]

EXECUTORS = ("process", "ray")


def default_workers() -> int:
    """One worker per CPU core, at most 2 (each XLA process keeps about a core busy)."""
    return min(2, os.cpu_count() or 1)


class ExecutorUnavailable(UserError, RuntimeError):
    """The executor asked for cannot start (its extra is not installed, no cluster at the
    address); the message says how to fix it (install the extra, start a cluster, correct
    ``--address``)."""


class Executor(Protocol):
    """Runs jobs somewhere; see the module docstring."""

    @property
    def slots(self) -> int:
        """How many jobs may run at once."""

    def describe(self) -> str:
        """One line for the log: where the jobs run."""

    def submit(self, fn: Callable[..., Any], args: tuple, *, name: str,
               resources: dict[str, float]) -> concurrent.futures.Future:
        """Start ``fn(*args)``; the future gives ``(result, seconds)`` or raises."""

    def close(self) -> None:
        """Release the workers (a pool shared by several runs closes once)."""


def run_timed(fn: Callable[..., Any], args: tuple, cwd: str | None = None) -> tuple[Any, float]:
    """``(fn(*args), seconds)`` — what every executor's worker runs. ``cwd``: the driver's
    working directory, so relative paths mean the same on a worker."""
    if cwd is not None and os.path.isdir(cwd) and os.getcwd() != cwd:
        os.chdir(cwd)
    t0 = time.perf_counter()
    return fn(*args), time.perf_counter() - t0


def _end_with(parent: int) -> None:
    """Make this worker die with the driver ``parent``, however the driver ends (``kill -9``
    included): the kernel's parent-death signal where there is one (Linux), and a watchdog
    thread that exits once the worker has been reparented."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the driver died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="hypermpc-driver-watchdog", daemon=True).start()


def _init_worker(parent: int, counter, cores: tuple[int, ...]) -> None:
    """Pool initializer: end with the driver; the ``i``-th worker started runs on core
    ``cores[i % len]`` (no pinning without cores)."""
    _end_with(parent)
    if cores:
        with counter.get_lock():
            index = counter.value
            counter.value += 1
        os.sched_setaffinity(0, {cores[index % len(cores)]})


def _cores() -> tuple[int, ...]:
    return tuple(sorted(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else ()


class ProcessExecutor:
    """Worker processes on this machine (``spawn``: JAX's threads do not survive ``fork``).

    The processes start on the first job and stay until :meth:`close`, so every phase of an
    experiment shares them; they end with the driver however it ends (a killed driver
    leaves no worker training into its output folder). With ``pin`` (the default) and no
    more workers than cores, each worker runs on a core of its own: two trainings that share
    both cores interfere and each runs markedly slower than on a core of its own
    (``benchmarks/train_concurrency.py``).
    """

    def __init__(self, workers: int, pin: bool = True) -> None:
        if workers < 1:
            raise ConfigError(f"workers must be >= 1, got {workers}")
        self._workers = workers
        cores = _cores()
        self._cores = cores if pin and 1 < workers <= len(cores) else ()
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    @property
    def slots(self) -> int:
        return self._workers

    def describe(self) -> str:
        return f"{self._workers} processes" + (", one core each" if self._cores else "")

    def submit(self, fn, args, *, name, resources):
        del name, resources  # one job per process
        if self._pool is None:
            context = multiprocessing.get_context("spawn")
            self._pool = concurrent.futures.ProcessPoolExecutor(
                self._workers, mp_context=context, initializer=_init_worker,
                initargs=(os.getpid(), context.Value("i", 0), self._cores))
        return self._pool.submit(run_timed, fn, args)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


def _check_address(address: str) -> None:
    """A Ray address must be ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``, and something
    must listen there (checked before Ray's own connection attempt, whose errors are about
    other things, e.g. authentication tokens)."""
    import socket

    if address == "auto":
        return
    body = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ExecutorUnavailable(f"--address {address}: not HOST:PORT (e.g. 10.0.0.1:6379), "
                                  "ray://HOST:10001 or auto")
    try:
        with socket.create_connection((host, int(port)), timeout=3):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ExecutorUnavailable(
            f"--address {address}: nothing answers there ({reason}); start a cluster with "
            f"`ray start --head --port {port}` on {host}, or leave --address out for a local "
            "instance") from None


class RayExecutor:
    """Jobs as Ray tasks: on a local Ray instance this executor starts (``address=None``,
    ``num_cpus`` CPUs) or on a running cluster (``address="auto"`` or ``"ray://HOST:10001"``
    or ``"HOST:6379"``).

    Each job asks Ray for its ``resources`` (``cpus``, default 1; ``gpus``, default 0, or
    ``train_gpus`` for a training job: one whose name, after any ``seed_S/`` prefix, starts
    with ``train:``; Ray then sets ``CUDA_VISIBLE_DEVICES`` for it). A
    job whose worker dies (a lost node, a killed process) is retried ``max_retries`` times;
    a job that raises is not retried (training is deterministic: it would raise again) and
    is reported by name by the pool.

    Raises:
        ExecutorUnavailable: Ray is not installed or no cluster answers at ``address``.
    """

    def __init__(self, address: str | None = None, *, num_cpus: int | None = None,
                 max_retries: int = 2, train_gpus: float = 0.0) -> None:
        if not train_gpus >= 0:
            raise ConfigError(f"train_gpus must be >= 0, got {train_gpus}")
        try:
            import ray
        except ImportError as exc:
            raise ExecutorUnavailable(
                "--executor ray needs Ray: pip install \"hypermpc[ray]\"") from exc
        self._ray = ray
        self._address = address
        self._num_cpus = num_cpus
        self._max_retries = max_retries
        self._train_gpus = float(train_gpus)
        self._cwd = os.getcwd()
        self._remote = None
        self._started = False
        if address is not None:
            _check_address(address)
            self._connect()  # a wrong address fails now, not after the data are generated

    def _connect(self) -> None:
        """Start the local instance or join the cluster, once (a local instance starts on
        the first job, so its processes do not compete with the data generation)."""
        if self._remote is not None:
            return
        ray = self._ray
        if not ray.is_initialized():
            try:
                with warnings.catch_warnings():
                    # Ray starts its processes by fork + exec; JAX's fork hook warns about a
                    # fork of a multithreaded process, which the exec makes harmless
                    warnings.filterwarnings("ignore", r"os\.fork\(\) was called",
                                            RuntimeWarning)
                    if self._address is None:
                        ray.init(num_cpus=self._num_cpus, include_dashboard=False,
                                 logging_level="WARNING", log_to_driver=True)
                    else:
                        ray.init(address=self._address, logging_level="WARNING",
                                 log_to_driver=True)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                if self._address is None:
                    raise ExecutorUnavailable(
                        f"--executor ray: the local Ray instance did not start ({exc})"
                    ) from exc
                raise ExecutorUnavailable(
                    f"--address {self._address}: no Ray cluster answers ({exc}); start one "
                    "with `ray start --head` or leave --address out for a local instance"
                ) from exc
            self._started = True
        self._remote = ray.remote(run_timed)

    @property
    def slots(self) -> int:
        if self._remote is None and self._address is None and not self._ray.is_initialized():
            # the local instance starts on the first job with this many CPUs
            return max(1, self._num_cpus or os.cpu_count() or 1)
        self._connect()
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def describe(self) -> str:
        where = "a local Ray instance" if self._address is None else f"Ray at {self._address}"
        return f"{where} ({self.slots} CPUs)"

    def task_options(self, name: str, resources: dict[str, float]) -> dict:
        """The Ray options of the job called ``name``."""
        gpus = resources.get("gpus", 0.0)
        if name.rsplit("/", 1)[-1].startswith("train:"):
            gpus = max(gpus, self._train_gpus)
        return {"num_cpus": resources.get("cpus", 1.0), "num_gpus": gpus,
                "max_retries": self._max_retries, "retry_exceptions": False, "name": name}

    def submit(self, fn, args, *, name, resources):
        options = self.task_options(name, resources)
        self._connect()
        return self._remote.options(**options).remote(fn, args, self._cwd).future()

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False
        self._remote = None


def make_executor(name: str = "process", *, workers: int | None = None,
                  address: str | None = None, train_gpus: float = 0.0) -> Executor:
    """The executor called ``name`` (:data:`EXECUTORS`).

    Args:
        name: ``"process"`` (this machine's processes) or ``"ray"``.
        workers: processes (``process``), or the CPUs of a local Ray instance (``ray``
            without ``address``; default: every core).
        address: a running Ray cluster (``ray`` only).
        train_gpus: GPUs each training job asks for (``ray`` only).
    """
    if name == "process":
        if address is not None or train_gpus:
            raise ConfigError("--address and --train-gpus are for --executor ray")
        return ProcessExecutor(default_workers() if workers is None else workers)
    if name == "ray":
        return RayExecutor(address, num_cpus=workers if address is None else None,
                           train_gpus=train_gpus)
    raise ConfigError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")
