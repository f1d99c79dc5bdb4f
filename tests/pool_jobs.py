"""Job functions for the job-pool tests: module-level, so worker processes can import them
(``tests/`` is on their path) and Ray can pickle them by value."""

from pathlib import Path

import numpy as np

from hypermpc.experiment.jobs import Job


def square_sum(seed: int, *parts: float) -> float:
    """A job with some numerical work whose result depends on its seed and inputs."""
    x = np.random.default_rng(seed).normal(size=1000)
    return float(np.sum(x**2)) + sum(parts)


def boom(message: str) -> None:
    raise ValueError(message)


def example_jobs() -> list[Job]:
    return [Job("a", square_sum, (0,)), Job("b", square_sum, (1,)),
            Job("bad", boom, ("boom",)), Job("after_bad", square_sum, (2,), after=("bad",)),
            Job("c", square_sum, (3, 1.5), after=("a", "b"), resources={"cpus": 1})]


def outcome_table(outcomes) -> dict:
    return {n: (o.result, o.error, o.skipped) for n, o in outcomes.items()}



def affinity_after(seconds: float, meet: str | None = None, n: int = 2
                   ) -> tuple[int, ...]:
    """The cores this worker may run on, after ``seconds``; with ``meet`` (a folder) only
    once ``n`` jobs are running at once (each leaves its pid there), so each is in a worker
    of its own however slowly the pool's workers start."""
    import os
    import time

    time.sleep(seconds)
    if meet is not None:
        (Path(meet) / str(os.getpid())).touch()
        deadline = time.monotonic() + 120
        while len(list(Path(meet).iterdir())) < n and time.monotonic() < deadline:
            time.sleep(0.05)
    return tuple(sorted(os.sched_getaffinity(0)))


