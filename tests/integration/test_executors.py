"""Where the job pool's jobs run: this machine's processes; executors as user errors; seeds."""


import numpy as np
import pytest
from click.testing import CliRunner
from pool_jobs import affinity_after

from hypermpc.cli import main
from hypermpc.experiment import get_system
from hypermpc.experiment.executors import ExecutorUnavailable, make_executor


def test_unknown_executor_and_misplaced_address_are_user_errors():
    with pytest.raises(ValueError, match="unknown executor 'slurm'"):
        make_executor("slurm")
    with pytest.raises(ValueError, match="--address and --train-gpus are for --executor ray"):
        make_executor("process", address="auto")
    result = CliRunner().invoke(main, ["reproduce", "pendulum", "--preset", "tiny", "--out",
                                       "unused", "--address", "auto"])
    assert result.exit_code == 2 and "--address needs --executor ray" in result.output
    result = CliRunner().invoke(main, ["reproduce", "pendulum", "--preset", "tiny", "--out",
                                       "unused", "--train-gpus", "0.5"])
    assert result.exit_code == 2 and "--train-gpus needs --executor ray" in result.output
    result = CliRunner().invoke(main, ["reproduce", "pendulum", "--preset", "tiny", "--out",
                                       "unused", "--seeds", "0,x"])
    assert result.exit_code == 2 and "comma-separated integers" in result.output


def test_ray_without_the_extra_says_how_to_install(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ExecutorUnavailable, match=r'pip install "hypermpc\[ray\]"'):
        make_executor("ray")



def _payload(errors: dict, costs: dict, met: list) -> dict:
    return {"prediction": {n: {"error_mean": e, "error_median": e / 2, "improvement_pct": None}
                           for n, e in errors.items()},
            "mpc": {n: {"cost_mean": c, "success_rate": 1.0, "solver_failure_rate": 0.0,
                        "solve_ms_p95": 1.0} for n, c in costs.items()},
            "checks": [{"label": f"check {i}", "met": m} for i, m in enumerate(met)]}


def test_seed_summary_is_mean_and_std_across_seeds_with_missing_values_left_out():
    from hypermpc.experiment.report import render_seeds_report
    from hypermpc.experiment.seeds import seeds_payload

    system = get_system("pendulum")
    payloads = {0: _payload({"const_l": 1.0, "hyperpm": 0.5}, {"hyperpm": 20.0}, [True, True]),
                1: _payload({"const_l": 3.0, "hyperpm": 0.7}, {"hyperpm": 30.0}, [True, False]),
                2: _payload({"const_l": 2.0}, {"hyperpm": 40.0}, [False, True])}
    payloads[2]["failed_jobs"] = {"train:hyperpm": "ValueError: x"}
    summary = seeds_payload(system, system.preset("tiny"), payloads, data_seed=7)
    const = summary["prediction"]["const_l"]["error_mean"]
    assert const["mean"] == pytest.approx(2.0) and const["n"] == 3
    assert const["std"] == pytest.approx(np.std([1.0, 3.0, 2.0]))
    hyper = summary["prediction"]["hyperpm"]["error_mean"]
    assert hyper["n"] == 2 and hyper["mean"] == pytest.approx(0.6)
    assert hyper["per_seed"] == {"0": 0.5, "1": 0.7, "2": None}
    assert summary["mpc"]["hyperpm"]["cost_mean"]["mean"] == pytest.approx(30.0)
    assert summary["checks"][1]["met"] == {"0": True, "1": False, "2": True}
    assert summary["failed_jobs"] == {"seed_2/train:hyperpm": "ValueError: x"}
    summary["timing"] = {"total_s": 1.0, "data_s": 0.1, "pool_s": 0.8, "executor": "x"}
    summary["environment"] = {"python": "3.11", "platform": "p", "packages": {}}
    report = render_seeds_report(system, summary)
    assert "| `hyperpm` | 0.6 ± 0.1 (2) | 0.5 | 0.7 | — |" in report
    assert "**not met**" in report and "seed_2/train:hyperpm" in report


def test_training_jobs_ask_ray_for_the_gpus_given_and_the_others_for_none():
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install '.[ray]')")
    from hypermpc.experiment.executors import RayExecutor

    executor = RayExecutor(num_cpus=2, train_gpus=0.5)  # nothing starts before a job
    assert executor.task_options("train:hyperpm", {})["num_gpus"] == 0.5
    assert executor.task_options("seed_1/train:hd_l", {"cpus": 1})["num_gpus"] == 0.5
    assert executor.task_options("control:swingup:hyperpm", {})["num_gpus"] == 0.0
    assert executor.task_options("data:oracle", {"gpus": 1.0})["num_gpus"] == 1.0
    assert executor.task_options("train:x", {})["retry_exceptions"] is False


@pytest.mark.skipif(not hasattr(__import__("os"), "sched_setaffinity")
                    or len(__import__("os").sched_getaffinity(0)) < 2,
                    reason="needs two cores and CPU affinity (Linux)")
def test_two_process_workers_run_on_a_core_each(tmp_path):
    import os

    from hypermpc.experiment.executors import ProcessExecutor

    cores = set(os.sched_getaffinity(0))
    executor = ProcessExecutor(2)
    assert executor.describe() == "2 processes, one core each"
    try:
        # the two jobs wait for each other: each runs in a worker of its own
        futures = [executor.submit(affinity_after, (0.0, str(tmp_path)), name=f"j{i}",
                                   resources={}) for i in range(2)]
        seen = [f.result()[0] for f in futures]
    finally:
        executor.close()
    assert all(len(s) == 1 and set(s) <= cores for s in seen)
    assert seen[0] != seen[1]
    unpinned = ProcessExecutor(2, pin=False)
    assert unpinned.describe() == "2 processes"
    try:
        assert set(unpinned.submit(affinity_after, (0.0,), name="j", resources={})
                   .result()[0]) == cores
    finally:
        unpinned.close()
