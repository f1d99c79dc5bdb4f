"""Reusing runs: only a completed run with the same configuration and data is kept."""

from dataclasses import replace

import pytest

from hypermpc.experiment import get_system
from hypermpc.experiment.pipeline import RunExists, train_run
from hypermpc.systems.pendulum.data import generate_pendulum_data
from hypermpc.training.checkpoint import RunHistory

PENDULUM = get_system("pendulum")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return generate_pendulum_data(tmp_path_factory.mktemp("reuse") / "data", 12, seed=1,
                                  episode_s=1.0)


def _train(data, run, **kwargs):
    return train_run(PENDULUM, "const_l", data, run, preset_name="tiny", **kwargs)


def test_reuse_keeps_only_a_completed_run_of_the_same_configuration_and_data(data, tmp_path):
    run = tmp_path / "const_l"
    first = _train(data, run, reuse=True)
    assert not first.reused and first.status == "completed"
    again = _train(data, run, reuse=True)
    assert again.reused and again.best_val_error == first.best_val_error
    assert not _train(data, run, reuse=True, seed=1).reused  # another seed: trained again
    assert not _train(data, run, reuse=True, seed=1, epochs=3).reused  # another schedule
    assert _train(data, run, reuse=True, seed=1, epochs=3).reused
    # an interrupted run (its process was killed: "running" without a lock) is trained again
    history = RunHistory.read(run)
    replace(history, status="running").write(run)
    assert RunHistory.status_of(run) == "interrupted"
    assert not _train(data, run, reuse=True, seed=1, epochs=3).reused


def test_reuse_retrains_on_other_data_with_the_same_episode_ids(data, tmp_path):
    other = generate_pendulum_data(tmp_path / "other", 12, seed=2, episode_s=1.0)
    run = tmp_path / "run"
    _train(data, run, reuse=True)
    assert not _train(other, run, reuse=True).reused


def test_an_existing_run_is_neither_replaced_nor_continued_silently(data, tmp_path):
    run = tmp_path / "run"
    _train(data, run)
    with pytest.raises(RunExists, match="--resume .* --overwrite"):
        _train(data, run)
    with pytest.raises(RunExists, match="seed"):
        _train(data, run, resume=True, seed=5)
    with pytest.raises(RunExists, match="fewer"):
        _train(data, run, resume=True, epochs=1)
    assert _train(data, run, resume=True, epochs=3).status == "completed"
    assert len(RunHistory.read(run).history) == 3
    assert _train(data, run, overwrite=True).status == "completed"
    assert len(RunHistory.read(run).history) == 2
