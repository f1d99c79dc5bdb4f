"""What the engine writes once for every system: the paper's predictors, the tiny preset,
tables, comparisons against a base predictor and cost relative to a reference controller."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from hypermpc.experiment import (
    PAPER_PREDICTORS,
    BaseComparison,
    Change,
    PaperPredictors,
    Preset,
    RelativeCost,
    comparison_section,
    relative_cost_section,
    tiny_preset,
)
from hypermpc.experiment.tables import Table
from hypermpc.predictors import HyperDynamicsConfig, HyperPMConfig, PredictorSpec, ResidualConfig
from hypermpc.training import TrainConfig

HYPERPM = HyperPMConfig(n_control_points=8, gru_size=4, features=8, hidden2=16, delta_max=1.0,
                        sigma_robust=0.2, band=2, last_point_on_const=True)
NETWORKS = PaperPredictors(HYPERPM, hd_s=HyperDynamicsConfig(4, 8),
                           hd_l=HyperDynamicsConfig(8, 16), res=ResidualConfig((8,), (0,)))


def test_the_paper_predictors_are_the_papers_modes_batches_and_initialisation():
    specs = {s.name: s for s in NETWORKS.specs()}
    assert tuple(specs) == PAPER_PREDICTORS
    assert {n: s.mode for n, s in specs.items() if s.mode == "single"} == {
        "const_s": "single", "hd_s": "single"}
    assert {s.batch_size for s in specs.values() if s.mode == "long"} == {128}
    assert specs["const_l"].init_from is None and specs["hd_l"].init_from == "const_l"
    assert specs["hyperpm"].n_reg == specs["hyperpm_eac"].n_reg == 0.05
    assert specs["hyperpm_eac"].architecture.use_planned_controls is False
    assert specs["hyperpm"].architecture == HYPERPM and specs["res"].kind == "residual"


def test_a_system_orders_the_paper_predictors_and_adds_its_own():
    own = PredictorSpec("dob_like", "long", 64)
    order = ("const_l", "dob_like", "hyperpm")
    specs = PaperPredictors(HYPERPM, batch_sizes={"hyperpm": 32}).specs(order, others=(own,))
    assert [s.name for s in specs] == list(order) and specs[1] is own
    assert specs[2].batch_size == 32
    with pytest.raises(ValueError, match="hd_l="):
        PaperPredictors(HYPERPM).spec("hd_l")
    with pytest.raises(ValueError, match="not a paper predictor"):
        PaperPredictors(HYPERPM).spec("dob")


def test_the_tiny_preset_cuts_a_quick_one_down():
    quick = Preset("quick", 50, 100, 5, 10, 10, TrainConfig(epochs=40, lr=5e-3),
                   NETWORKS.specs(), steps={"const_l": (12, 100)},
                   extras=(PredictorSpec("extra", "long", 128),))
    tiny = tiny_preset(quick, history=5, n_episodes=12)
    assert tiny.name == "tiny" and tiny.history == 5 and tiny.horizon == 100
    assert tiny.n_episodes == 12 and not tiny.steps and not tiny.extras
    assert tiny.names == quick.names and {s.batch_size for s in tiny.predictors} == {16}
    assert tiny.train.epochs == 2 and tiny.train.steps_per_epoch == 3


def test_a_table_renders_rows_under_its_columns_and_rejects_a_short_row():
    assert Table(("a", "b"), [("1", "2")]).markdown() == ["| a | b |", "|---|---|", "| 1 | 2 |"]
    with pytest.raises(ValueError, match="2 columns"):
        Table(("a", "b"), [("1",)])


def test_a_table_renders_as_csv_and_json_with_the_same_cells():
    table = Table(("model", "error"), [("`hyperpm`", "0.1, ±0.2"), ("const_l", "—")])
    assert table.csv() == 'model,error\n`hyperpm`,"0.1, ±0.2"\nconst_l,—\n'
    assert json.loads(table.json()) == [{"model": "`hyperpm`", "error": "0.1, ±0.2"},
                                        {"model": "const_l", "error": "—"}]


def _prediction(**errors):
    return {"prediction": {n: {"error_mean": e} for n, e in errors.items()}}


def test_a_comparison_with_one_base_or_a_base_per_predictor():
    single = comparison_section(BaseComparison(
        "k", "t", "b", ("model", "error", "change", "paper", "paper change"), {"a": 2.0, "b": 1.0},
        rows=("b", "a", "missing"), change=Change.DETERIORATION, base_row="—"))
    rows = single.compute(SimpleNamespace(payload=_prediction(a=4.0, b=1.0)))
    assert list(rows) == ["b", "a"] and "base" not in rows["a"]
    assert rows["a"]["deterioration_pct"] == 75.0 and rows["a"]["paper_deterioration_pct"] == 50.0
    assert single.render(rows, {})[2:] == ["| `b` | 1 | — | 1 | — |",
                                           "| `a` | 4 | 75.00 | 2 | 50.00 |"]
    by_base = comparison_section(BaseComparison(
        "k", "t", {"b": "b", "a": "b"}, ("base", "model", "error", "change", "paper", "pc"),
        base_labels={"b": "nominal"}))
    rows = by_base.compute(SimpleNamespace(payload=_prediction(a=0.5, b=1.0)))
    assert rows["a"] == {"base": "b", "error": 0.5, "improvement_pct": 50.0,
                         "paper_error": None, "paper_improvement_pct": None}
    assert by_base.render(rows, {})[3] == "| nominal | `a` | 0.5 | 50.00 | — | — |"
    assert comparison_section(BaseComparison("k", "t", "x", ("m",) * 5, rows=("a",))).compute(
        SimpleNamespace(payload=_prediction(a=1.0))) is None


def test_cost_relative_to_a_reference_controller():
    section = relative_cost_section(RelativeCost("k", "t", "ref", (("rmse", "RMSE"),),
                                                 note=("A note.",)))
    system = SimpleNamespace(task=lambda name: SimpleNamespace(name="hold"),
                             results_key=lambda name: "mpc")
    mpc = {"ref": {"cost_mean": 2.0, "rmse": 0.5}, "other": {"cost_mean": 1.0}}
    rows = section.compute(SimpleNamespace(system=system, payload={"mpc": mpc}))
    assert rows == {"ref": {"cost_relative_to_ref": 1.0, "rmse": 0.5},
                    "other": {"cost_relative_to_ref": 0.5, "rmse": None}}
    assert section.render(rows, {}) == [
        "| controller | cost / `ref`'s | RMSE |", "|---|---|---|", "| `ref` | 1.000 | 0.500 |",
        "| `other` | 0.500 | — |", "", "A note."]
    assert section.compute(SimpleNamespace(system=system, payload={"mpc": {}})) is None



def test_planned_training_windows_take_the_logs_plans_and_the_other_episodes_applied_controls():
    from hypermpc.data import Dataset, DatasetSchema, Episode, FutureControls
    from hypermpc.experiment.splits import split_windows

    rng = np.random.default_rng(0)
    steps, horizon = 12, 3

    def episode(i, planned):
        return Episode(i, np.arange(steps) * 0.1, rng.normal(size=(steps, 2)),
                       rng.normal(size=(steps, 1)),
                       planned=rng.normal(size=(steps, horizon, 1)) if planned else None)

    data = Dataset(DatasetSchema(model="m", sample_time=0.1, states={"a": "a", "b": "b"},
                                 controls={"u": "u"}), (episode("open", False),
                                                        episode("log", True)))
    preset = SimpleNamespace(history=2, horizon=horizon, stride=lambda split: 1)
    applied = split_windows(data, ["open", "log"], preset, "train")
    planned = split_windows(data, ["open", "log"], preset, "train",
                            future=FutureControls.PLANNED)
    assert len(planned) == len(applied) == 2 * (steps - 2 - horizon + 1)
    log, opened = data.episodes[1], data.episodes[0]
    is_log = planned.episode == 0  # the logs' windows come first
    np.testing.assert_array_equal(planned.controls[is_log], log.planned[planned.start[is_log]])
    np.testing.assert_array_equal(planned.controls[~is_log],
                                  applied.controls[applied.episode == 0])
    np.testing.assert_array_equal(planned.states[~is_log], applied.states[applied.episode == 0])
    assert not np.array_equal(planned.controls[is_log], applied.controls[applied.episode == 1])
    assert set(planned.episode) == {0, 1} and opened.planned is None
