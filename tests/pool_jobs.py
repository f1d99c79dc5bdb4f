"""Job functions for the job-pool tests: module-level, so worker processes can import them
(``tests/`` is on their path) and Ray can pickle them by value."""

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



def affinity_after(seconds: float) -> tuple[int, ...]:
    import os
    import time

    time.sleep(seconds)  # both jobs run at once, one per worker
    return tuple(sorted(os.sched_getaffinity(0)))


