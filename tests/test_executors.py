"""Where the job pool's jobs run: this machine's processes or Ray tasks, same results; seeds."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from hypermpc.cli import main
from hypermpc.experiment import get_system, reproduce
from hypermpc.experiment.executors import ExecutorUnavailable, make_executor
from hypermpc.experiment.jobs import Job, JobPool


def _square_sum(seed: int, *parts: float) -> float:
    """A job with some numerical work whose result depends on its seed and inputs."""
    x = np.random.default_rng(seed).normal(size=1000)
    return float(np.sum(x**2)) + sum(parts)


def _boom(message: str) -> None:
    raise ValueError(message)


def _jobs() -> list[Job]:
    return [Job("a", _square_sum, (0,)), Job("b", _square_sum, (1,)),
            Job("bad", _boom, ("boom",)), Job("after_bad", _square_sum, (2,), after=("bad",)),
            Job("c", _square_sum, (3, 1.5), after=("a", "b"), resources={"cpus": 1})]


def _results(outcomes) -> dict:
    return {n: (o.result, o.error, o.skipped) for n, o in outcomes.items()}


@pytest.fixture(scope="module")
def ray_executor():
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install '.[ray]')")
    executor = make_executor("ray", workers=2)
    yield executor
    executor.close()


def test_jobs_give_the_same_outcomes_in_processes_in_process_and_on_ray(ray_executor):
    inline = _results(JobPool(1, log=lambda _: None).run(_jobs()))
    with JobPool(2, log=lambda _: None) as pool:
        processes = _results(pool.run(_jobs()))
    ray_pool = JobPool(log=lambda _: None, executor=ray_executor)
    assert ray_pool.workers == 2 and "Ray" in ray_pool.describe()
    on_ray = _results(ray_pool.run(_jobs()))
    assert inline == processes == on_ray
    # a job that raises is reported by name with its own error; what waits for it is skipped
    assert on_ray["bad"] == (None, "ValueError: boom", False)
    assert on_ray["after_bad"] == (None, "skipped: bad failed", True)
    assert on_ray["c"][0] == pytest.approx(_square_sum(3, 1.5))


def test_unknown_executor_and_misplaced_address_are_user_errors():
    with pytest.raises(ValueError, match="unknown executor 'slurm'"):
        make_executor("slurm")
    with pytest.raises(ValueError, match="--address is for --executor ray"):
        make_executor("process", address="auto")
    result = CliRunner().invoke(main, ["reproduce", "pendulum", "--preset", "tiny", "--out",
                                       "unused", "--address", "auto"])
    assert result.exit_code == 2 and "--address needs --executor ray" in result.output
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


@pytest.mark.slow
def test_seeds_on_ray_match_single_seed_runs_in_processes(ray_executor, tmp_path):
    """``--seeds 0,1`` on Ray: each seed's experiment is the one ``--seed`` gives in the
    process pool (training seed 1 on the data of seed 0 included), and the summary's mean and
    std are those of the seeds' numbers."""
    runner = CliRunner()
    data = tmp_path / "data"
    result = runner.invoke(main, ["generate", "pendulum", "--out", str(data), "--episodes", "12",
                                  "--seed", "1"])
    assert result.exit_code == 0, result.output
    system = get_system("pendulum")
    plain = reproduce(system, "tiny", tmp_path / "plain", data_path=data, seed=0, workers=2,
                      log=lambda _: None, verbose=False)
    summary = reproduce(system, "tiny", tmp_path / "seeds", data_path=data, seed=0,
                        seeds=[0, 1], executor=ray_executor, log=lambda _: None,
                        verbose=False)
    per_seed = {s: json.loads((tmp_path / "seeds" / f"seed_{s}" / "results.json").read_text())
                for s in (0, 1)}
    for name, row in plain["prediction"].items():
        assert per_seed[0]["prediction"][name]["error_mean"] == row["error_mean"], name
    assert per_seed[0]["mpc"]["hyperpm"]["cost_mean"] == plain["mpc"]["hyperpm"]["cost_mean"]
    assert per_seed[0]["settings"]["seed"] == 0 and per_seed[1]["settings"]["seed"] == 1
    errors = [per_seed[s]["prediction"]["hyperpm"]["error_mean"] for s in (0, 1)]
    assert errors[0] != errors[1]  # the training seed matters
    row = summary["prediction"]["hyperpm"]["error_mean"]
    assert row["per_seed"] == {"0": errors[0], "1": errors[1]} and row["n"] == 2
    assert row["mean"] == pytest.approx(np.mean(errors))
    assert row["std"] == pytest.approx(np.std(errors))
    assert set(summary["mpc"]) == set(plain["mpc"])
    assert "Ray" in summary["timing"]["executor"]
    report = (tmp_path / "seeds" / "report.md").read_text()
    assert "| `hyperpm` | " in report and "seed 1" in report and "0.447" in report
    on_disk = json.loads((tmp_path / "seeds" / "results.json").read_text())
    assert on_disk["seeds"] == [0, 1] and on_disk["prediction"] == summary["prediction"]
