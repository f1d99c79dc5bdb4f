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
    assert spec.history_rates is False  # the drone's default (docs/drone.md)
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


def test_a_sweep_compares_each_value_with_the_first_window_by_window_in_each_class():
    from types import SimpleNamespace

    import numpy as np

    from hypermpc.experiment import WindowClass
    from hypermpc.experiment.sweep import _paired_by_class

    windows = SimpleNamespace(episode=np.zeros(4, int), start=np.arange(4),
                              flag=np.array([True, True, False, False]))
    system = SimpleNamespace(window_classes=(WindowClass("flagged", lambda w: w.flag),))
    first = {"windows": windows, "errors": np.array([1.0, 1.0, 2.0, 2.0])}
    better = {"windows": windows, "errors": np.array([0.5, 2.0, 1.0, 1.0])}
    other = {"windows": SimpleNamespace(episode=np.zeros(3, int), start=np.arange(3)),
             "errors": np.ones(3)}  # other windows (e.g. a longer history): not compared
    out = _paired_by_class(system, ["a=1", "a=2", "a=3"], [first, better, other])
    assert list(out) == ["a=2"] and out["a=2"]["against"] == "a=1"
    assert out["a=2"]["flagged"] == {"windows": 2, "error_ratio": 1.25, "win_rate": 0.5}
    assert out["a=2"]["all"] == {"windows": 4, "error_ratio": 4.5 / 6, "win_rate": 0.75}
    assert _paired_by_class(SimpleNamespace(window_classes=()), ["a=1", "a=2"],
                            [first, better]) == {}
