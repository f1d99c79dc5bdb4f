"""The job pool on Ray: the same outcomes as in processes, a seed's experiment on Ray."""

import json

import pytest
from pool_jobs import example_jobs, outcome_table, square_sum

from hypermpc.experiment import get_system, reproduce
from hypermpc.experiment.executors import make_executor
from hypermpc.experiment.jobs import JobPool


@pytest.fixture(scope="module")
def ray_executor():
    ray = pytest.importorskip("ray",
                              reason="the ray extra is not installed (pip install '.[ray]')")
    # the tests' modules are not importable in Ray's workers: send the job functions by value
    import pool_jobs

    ray.cloudpickle.register_pickle_by_value(pool_jobs)
    executor = make_executor("ray", workers=2)
    # a local instance starts on the first job, not while the data are generated
    assert not ray.is_initialized()
    yield executor
    executor.close()



def test_jobs_give_the_same_outcomes_in_processes_in_process_and_on_ray(ray_executor):
    inline = outcome_table(JobPool(1, log=lambda _: None).run(example_jobs()))
    with JobPool(2, log=lambda _: None) as pool:
        processes = outcome_table(pool.run(example_jobs()))
    ray_pool = JobPool(log=lambda _: None, executor=ray_executor)
    assert ray_pool.workers == 2 and "Ray" in ray_pool.describe()
    on_ray = outcome_table(ray_pool.run(example_jobs()))
    assert ray_pool.describe() == "a local Ray instance (2 CPUs)"  # now the cluster's count
    assert inline == processes == on_ray
    # a job that raises is reported by name with its own error; what waits for it is skipped
    assert on_ray["bad"] == (None, "ValueError: boom", False)
    assert on_ray["after_bad"] == (None, "skipped: bad failed", True)
    assert on_ray["c"][0] == pytest.approx(square_sum(3, 1.5))



def test_a_seed_on_ray_is_the_experiment_the_process_pool_gives(ray_executor, tmp_path,
                                                                pendulum_data, pendulum_tiny):
    """``--seeds 0`` on Ray: the seed's experiment equals ``--seed 0`` in the process pool
    (the shared tiny experiment: the same prediction numbers, closed loops and checks), and
    the summary is written."""
    data = pendulum_data
    system = get_system("pendulum")
    plain = json.loads((pendulum_tiny / "results.json").read_text())
    summary = reproduce(system, "tiny", tmp_path / "seeds", data_path=data, seed=0,
                        seeds=[0], executor=ray_executor, log=lambda _: None, verbose=False)
    on_ray = json.loads((tmp_path / "seeds" / "seed_0" / "results.json").read_text())
    assert not on_ray.get("failed_jobs") and not plain.get("failed_jobs")
    assert on_ray["prediction"] == plain["prediction"]
    outcomes = ("cost_mean", "cost_std", "success_rate", "solver_failure_rate",
                "failed_step_fraction", "n_episodes")  # not the measured times
    assert list(on_ray["mpc"]) == list(plain["mpc"])
    for c, row in plain["mpc"].items():
        assert [on_ray["mpc"][c][k] for k in outcomes] == [row[k] for k in outcomes], c
    assert [c["met"] for c in on_ray["checks"]] == [c["met"] for c in plain["checks"]]
    row = summary["prediction"]["hyperpm"]["error_mean"]
    assert row == {"mean": plain["prediction"]["hyperpm"]["error_mean"], "std": 0.0, "n": 1,
                   "per_seed": {"0": plain["prediction"]["hyperpm"]["error_mean"]}}
    assert "Ray" in summary["timing"]["executor"]
    report = (tmp_path / "seeds" / "report.md").read_text()
    assert "| `hyperpm` | " in report and "seed 0" in report and "0.447" in report
    on_disk = json.loads((tmp_path / "seeds" / "results.json").read_text())
    assert on_disk["seeds"] == [0] and on_disk["prediction"] == summary["prediction"]

