"""The examples run and their pieces do what they say (tiny settings, constant models)."""

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_close, write_constant_run

from hypermpc.models import PENDULUM
from hypermpc.mpc.closed_loop import make_controller, run_episode
from hypermpc.mpc.solver import Plan
from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
THETA = np.array([1.05, 0.83, 0.11, 0.001, 1.69])  # a const_l-like fit of the backlash plant


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def swingup_episode():
    return load_example("swingup_episode")


@pytest.fixture
def episode(tmp_path):
    """A short episode of a constant model, with its plans kept."""
    run = write_constant_run(tmp_path / "runs" / "const_l", PENDULUM, THETA)
    task = SwingUp(replace(SwingUpConfig(), n_nodes=30, episode_s=0.5, n_episodes=1))
    plant = task.make_plant()
    initial = task.initial_conditions()[0]
    result = run_episode(make_controller(task, run, plant), plant, task, initial,
                         keep_plans=True)
    return task, initial, result, tmp_path / "runs"


def test_kept_plans_start_at_each_steps_state_and_carry_the_applied_control(episode):
    task, _, result, _ = episode
    assert len(result.plans) == result.applied.shape[0] == 50
    assert result.stage_theta.shape == (50, 30, PENDULUM.n_params)
    for t, plan in enumerate(result.plans):
        assert_close(plan.x[0], result.states[t], rtol=0, atol=1e-12)
        assert_close(np.clip(plan.x[1, 2], -1, 1), result.applied[t, 0], rtol=0)
    assert_close(result.stage_theta[:, 0], result.theta, rtol=0)


def test_episodes_keep_no_plans_unless_asked(episode, tmp_path):
    task, initial, _, runs = episode
    plant = task.make_plant()
    result = run_episode(make_controller(task, runs / "const_l", plant), plant, task, initial)
    assert result.plans is None and result.stage_theta is None


def test_replay_reproduces_the_episode_on_the_simulator(episode, swingup_episode):
    task, initial, result, _ = episode
    t = 20
    states, contact = swingup_episode.replay(task, initial, result.applied[:t],
                                             result.applied[t:, 0])
    assert_close(states, result.states[t:, :2], rtol=0, atol=1e-9)
    assert_close(contact, result.hidden["contact"][t:], rtol=0)


def test_abandoned_steps_are_the_steps_whose_plan_stops_reaching_the_top(swingup_episode):
    def plan(q_peak):
        q = np.linspace(0.0, q_peak, 11)
        return Plan(np.stack([q, np.zeros(11), np.zeros(11)], axis=-1), np.zeros((10, 1)))

    plans = [plan(1.0), plan(-3.1), plan(-3.0), plan(-2.0), plan(3.2), plan(2.0)]
    assert swingup_episode.abandoned_steps(plans, 10) == [3, 5]
    assert swingup_episode.abandoned_steps(plans, 5) == []  # the top lies past 5 nodes


def test_the_episode_example_compares_every_model_from_both_steps(episode, swingup_episode,
                                                                  capsys):
    _, _, _, runs = episode
    write_constant_run(runs / "hd_l", PENDULUM, THETA * [1, 1, 1, 1, 1.2])
    code = swingup_episode.main([str(runs), "--controller", "const_l", "--models",
                                 "const_l,hd_l", "--nodes", "30", "--seconds", "0.5",
                                 "--look-ahead", "0.2", "--at", "30"])
    out = capsys.readouterr().out
    assert code == 0, out
    rows = [line.split() for line in out.splitlines()
            if line.split()[:1] in (["const_l"], ["hd_l"]) and len(line.split()) == 5]
    assert [(r[0], r[1]) for r in rows] == [("const_l", "29"), ("const_l", "30"),
                                            ("hd_l", "29"), ("hd_l", "30")]
    assert len({r[4] for r in rows[::2]}) == 1  # one simulator column per start step
    assert swingup_episode.main([str(runs), "--controller", "const_l", "--models",
                                 "const_l", "--nodes", "30", "--seconds", "0.5",
                                 "--at", "3"]) == 2  # before a full history
