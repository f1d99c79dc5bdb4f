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
