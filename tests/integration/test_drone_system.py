"""The drone system end to end on tiny settings: data, the nominal and residual predictors,
tracking with every controller and both oracles, results and report."""


import numpy as np
import pytest

from hypermpc.experiment import get_system
from hypermpc.systems.drone.tracking import Tracking, TrackingConfig


def test_the_oracle_holds_the_measured_rope_force_on_the_vehicles_own_mass():
    class Plant:
        def hidden(self):
            return {"rope_fx": 1.0, "rope_fy": -2.0, "rope_fz": -4.9}

    task = Tracking.__new__(Tracking)  # the oracle needs no data
    task.settings = TrackingConfig(n_nodes=7)
    theta = get_system("drone").model.nominal
    oracle = task.oracle("oracle", theta, Plant())
    out = oracle(None, None, None)
    assert out.shape == (7, theta.size)
    assert np.all(out[:, 0] == 1.325) and np.all(out[:, 7:10] == [1.0, -2.0, -4.9])
    assert np.all(out[:, 1:7] == theta[1:7])


def test_tracking_follows_the_recorded_positions_and_scores_them(tmp_path):
    from hypermpc.data import Dataset, DatasetSchema, Episode

    states = np.zeros((400, 13))
    states[:, 0] = np.linspace(0, 2, 400)  # a straight line in x at 2 m
    states[:, 2], states[:, 3] = 2.0, 1.0
    schema = DatasetSchema(model="quadrotor", sample_time=0.01,
                           states={n: n for n in get_system("drone").model.state_names},
                           controls={f"t{k}": f"t{k}" for k in range(1, 5)})
    data = Dataset(schema, (Episode("0", np.arange(400) * 0.01, states, np.zeros((400, 4))),))
    task = Tracking(TrackingConfig(n_nodes=10, episode_s=1.0, cost_from_s=0.5), data)
    start = task.begin_episode(task.initial_conditions()[0])
    assert np.allclose(start[:3], [0, 0, 2]) and start[3] == 1.0
    reference = task.reference(395)
    assert reference.shape == (11, 13) and np.allclose(reference[-1, 0], 2.0)  # held at the end
    on_track = states[:101].copy()
    score = task.score(on_track, np.full((100, 4), task.initial_control()[0]))
    assert score.cost == pytest.approx(0.0, abs=1e-9) and score.success
    off = on_track.copy()
    off[:, 1] += 1.0  # one metre to the side
    score = task.score(off, np.full((100, 4), task.initial_control()[0]))
    assert not score.success and score.metrics["position_rmse"] == pytest.approx(1.0)
    assert score.cost == pytest.approx(100.0 * 50)  # q_eval y = 100 over the 50 scored steps


def test_extra_variants_train_by_name_but_not_in_reproduce():
    from dataclasses import replace

    from hypermpc.experiment.system import Preset

    system = get_system("drone")
    quick = system.preset("quick")
    assert "hyperpm_free_end" not in quick.names  # reproduce trains the table's models
    assert "hyperpm_free_end" in system.predictor_names  # … the CLI accepts the variant
    spec = quick.spec("hyperpm_free_end")
    assert spec.architecture.last_point_on_const is False
    assert quick.spec("hyperpm").architecture.last_point_on_const is True
    with pytest.raises(ValueError, match="duplicate predictor names"):
        replace(quick, extras=quick.extras + (quick.spec("hyperpm"),))
    with pytest.raises(ValueError, match="must come before"):
        Preset("p", 1, 2, 1, 1, 1, quick.train, predictors=quick.predictors[:1],
               extras=(replace(spec, init_from="hd_l"),))
