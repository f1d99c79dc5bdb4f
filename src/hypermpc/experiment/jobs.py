"""The engine's one job pool: independent jobs (training one predictor, one controller's
episodes, generating a dataset) run as soon as their dependencies are done, the longest
chain first — in worker processes on this machine or as Ray tasks on a cluster
(:mod:`hypermpc.experiment.executors`).

A job is a top-level function and picklable arguments (system *references*, paths,
names), so any worker process can run it. A job that raises is reported by name; the jobs
that depend on it are skipped and every other job still runs.
"""

from __future__ import annotations

import concurrent.futures
import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hypermpc.experiment.executors import Executor, ProcessExecutor, default_workers

__all__ = ["Job", "JobOutcome", "JobPool", "default_workers"]


@dataclass(frozen=True)
class Job:
    """One unit of work.

    Attributes:
        name: unique name (``train:hyperpm``, ``control:swingup:oracle``, ...).
        fn: a module-level function.
        args: its picklable arguments.
        after: names of the jobs that must finish first.
        cost: an estimate of its run time (any unit, the same for every job), for ordering.
        resources: what it asks of a cluster executor (``cpus``, ``gpus``; default one CPU).
    """

    name: str
    fn: Callable[..., Any]
    args: tuple = ()
    after: tuple[str, ...] = ()
    cost: float = 1.0
    resources: dict[str, float] = field(default_factory=dict)


@dataclass
class JobOutcome:
    """What a job returned, or the error that ended it (``skipped`` when a dependency failed)."""

    name: str
    result: Any = None
    error: str | None = None
    seconds: float = 0.0
    skipped: bool = False

    @property
    def ok(self) -> bool:
        return self.error is None


def error_text(exc: BaseException) -> str:
    """``Type: message`` of what a job raised (the original error of a Ray task's)."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        exc = cause
    return f"{type(exc).__name__}: {exc}"


@dataclass
class JobPool:
    """Runs jobs on ``executor`` (default: ``workers`` processes of this machine; ``workers
    = 1`` without an executor: in this process, in dependency order).

    The executor's workers are started once, on first use, and kept until :meth:`close`, so
    every phase of an experiment shares one pool. A pool given an executor closes it too.
    """

    workers: int = field(default_factory=default_workers)
    log: Callable[[str], None] = print
    executor: Executor | None = None

    def __post_init__(self) -> None:
        if self.executor is None and self.workers > 1:
            self.executor = ProcessExecutor(self.workers)
        if self.executor is not None:
            self.workers = self.executor.slots

    def describe(self) -> str:
        """Where the jobs run, for the log."""
        return "this process" if self.executor is None else self.executor.describe()

    def __enter__(self) -> JobPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.executor is not None:
            self.executor.close()

    def run(self, jobs: list[Job], on_done: Callable[[JobOutcome], None] | None = None
            ) -> dict[str, JobOutcome]:
        """Run every job; returns ``name -> outcome`` in the order given."""
        by_name = {j.name: j for j in jobs}
        if len(by_name) != len(jobs):
            raise ValueError("job names must be unique")
        for job in jobs:
            unknown = set(job.after) - set(by_name)
            if unknown:
                raise ValueError(f"job {job.name!r} waits for unknown jobs {sorted(unknown)}")
        priority = _critical_path(jobs)
        pending = {j.name for j in jobs}
        outcomes: dict[str, JobOutcome] = {}
        running: dict[concurrent.futures.Future, str] = {}

        def finish(outcome: JobOutcome) -> None:
            outcomes[outcome.name] = outcome
            if not outcome.ok and not outcome.skipped:
                self.log(f"  job {outcome.name} failed: {outcome.error}")
            if on_done is not None:
                on_done(outcome)

        while pending or running:
            for name in sorted(pending, key=lambda n: -priority[n]):
                failed = [d for d in by_name[name].after if d in outcomes
                          and not outcomes[d].ok]
                if failed:
                    pending.discard(name)
                    finish(JobOutcome(name, error=f"skipped: {failed[0]} failed",
                                      skipped=True))
            ready = sorted((n for n in pending
                            if all(d in outcomes for d in by_name[n].after)),
                           key=lambda n: -priority[n])
            if self.executor is None:
                if not ready:
                    break
                job = by_name[ready[0]]
                pending.discard(job.name)
                finish(self._run_here(job))
                continue
            for name in ready[: max(0, self.workers - len(running))]:
                pending.discard(name)
                job = by_name[name]
                running[self.executor.submit(job.fn, job.args, name=job.name,
                                             resources=job.resources)] = name
            if not running:
                break
            done, _ = concurrent.futures.wait(running,
                                              return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                name = running.pop(future)
                try:
                    result, seconds = future.result()
                    outcome = JobOutcome(name, result, seconds=seconds)
                except Exception as exc:  # noqa: BLE001 - reported by name, others go on
                    outcome = JobOutcome(name, error=error_text(exc))
                finish(outcome)  # outside the try: a failing callback is not the job's error
        return {j.name: outcomes[j.name] for j in jobs if j.name in outcomes}

    def _run_here(self, job: Job) -> JobOutcome:
        t0 = time.perf_counter()
        try:
            result = job.fn(*job.args)
        except Exception as exc:  # noqa: BLE001 - reported by name, others go on
            if os.environ.get("HYPERMPC_DEBUG"):
                traceback.print_exc()
            return JobOutcome(job.name, error=error_text(exc),
                              seconds=time.perf_counter() - t0)
        return JobOutcome(job.name, result, seconds=time.perf_counter() - t0)


def _critical_path(jobs: list[Job]) -> dict[str, float]:
    """Each job's cost plus the longest chain of jobs waiting for it."""
    children: dict[str, list[str]] = {j.name: [] for j in jobs}
    for job in jobs:
        for dep in job.after:
            children[dep].append(job.name)
    cost = {j.name: j.cost for j in jobs}
    memo: dict[str, float] = {}

    def chain(name: str) -> float:
        if name not in memo:
            memo[name] = cost[name] + max((chain(c) for c in children[name]), default=0.0)
        return memo[name]

    return {j.name: chain(j.name) for j in jobs}
