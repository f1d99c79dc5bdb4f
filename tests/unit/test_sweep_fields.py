"""What a sweep may vary: the predictor's settings, its optimiser's and the history length."""

import pytest

from hypermpc.experiment.sweep import parse_values
from hypermpc.experiment.system import with_override, with_window
from hypermpc.systems.drone.system import DRONE_SYSTEM


def test_the_history_length_is_a_window_setting_of_the_preset():
    preset = DRONE_SYSTEM.preset("quick")
    spec, train = preset.spec("hyperpm"), preset.train_config("hyperpm")
    assert parse_values(spec, train, "history", "50,100", history=preset.history) == [50, 100]
    assert with_override(spec, train, "history", 50) == (spec, train)  # not the predictor's
    longer = with_window(preset, {"history": 100, "lr": 1e-3})
    assert longer.history == 100 and longer.horizon == preset.horizon
    assert with_window(preset, {"lr": 1e-3}) is preset
    with pytest.raises(ValueError, match="at least 2 samples"):
        with_window(preset, {"history": 1})
    with pytest.raises(ValueError, match="history"):  # the message lists it among the choices
        with_override(spec, train, "histroy", 50)


def test_history_rates_is_a_setting_of_the_predictor():
    preset = DRONE_SYSTEM.preset("quick")
    spec, train = preset.spec("hyperpm"), preset.train_config("hyperpm")
    assert spec.history_rates is False
    assert parse_values(spec, train, "history_rates", "false,true") == [False, True]
    assert with_override(spec, train, "history_rates", True)[0].history_rates is True


def test_a_sweep_scores_each_run_with_the_systems_anticipation_section_as_the_predictor():
    from types import SimpleNamespace

    from hypermpc.experiment.sweep import _anticipation

    seen = []

    def compute(ctx):  # a stand-in section: scores a run by its name and its sample time
        (name, evaluation), = ctx.evaluations.items()
        seen.append((name, ctx.dataset.schema.sample_time))
        return {name: {"r2_horizontal": evaluation["score"], "_figure": 0},
                "truth_held": {"r2_horizontal": -2.0}}

    section = SimpleNamespace(key="anticipation", compute=compute)
    system = SimpleNamespace(sections=(SimpleNamespace(key="other"), section))
    config = SimpleNamespace(sample_time=0.01)
    rows = _anticipation(system, "hyperpm", [{"score": 0.1, "config": config},
                                             {"score": 0.6, "config": config}])
    assert rows == [{"r2_horizontal": 0.1, "truth_held": {"r2_horizontal": -2.0}},
                    {"r2_horizontal": 0.6, "truth_held": {"r2_horizontal": -2.0}}]
    assert seen == [("hyperpm", 0.01)] * 2
    assert _anticipation(SimpleNamespace(sections=()), "hyperpm", [{}]) is None
