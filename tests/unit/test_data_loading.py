"""Loading, checking and saving datasets (hypermpc.data.loading / schema)."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hypermpc.data import (
    DataError,
    Dataset,
    DatasetSchema,
    DataWarning,
    Episode,
    load_dataset,
    save_dataset,
)
from hypermpc.models import PENDULUM

TS = 0.01
FORMATS = ["csv", "parquet"]


def _frame(n: int = 20, seed: int = 0, t0: float = 0.0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    return pd.DataFrame({
        "t": t0 + TS * np.arange(n),
        "q": rng.normal(size=n),
        "dq": rng.normal(size=n),
        "u": rng.uniform(-1, 1, size=n),
        "backlash": rng.normal(size=n),
    })


def _schema_dict(**changes) -> dict:
    d = {
        "model": "pendulum",
        "sample_time": TS,
        "states": {"q": "q", "dq": "dq"},
        "controls": {"tau": "u"},
        "extras": {"backlash": "backlash"},
    }
    d.update(changes)
    return d


def _write(df: pd.DataFrame, path: Path) -> None:
    if path.suffix == ".csv":
        df.to_csv(path, index=False)
    else:
        df.to_parquet(path, index=False)


def _per_file(folder: Path, frames: list[pd.DataFrame], fmt: str, **schema) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k, df in enumerate(frames):
        _write(df, folder / f"episode_{k}.{fmt}")
    (folder / "schema.json").write_text(
        json.dumps(_schema_dict(files=[f"episode_*.{fmt}"], **schema)))
    return folder


def _with_column(folder: Path, frames: list[pd.DataFrame], fmt: str, ids=None,
                 **schema) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    ids = ids if ids is not None else [f"episode_{k}" for k in range(len(frames))]
    df = pd.concat([f.assign(run=i) for f, i in zip(frames, ids, strict=True)],
                   ignore_index=True)
    _write(df, folder / f"all.{fmt}")
    (folder / "schema.json").write_text(
        json.dumps(_schema_dict(files=[f"all.{fmt}"], episode_column="run", **schema)))
    return folder


def _assert_same_episodes(a: Dataset, b: Dataset) -> None:
    assert a.ids == b.ids
    for ea, eb in zip(a.episodes, b.episodes, strict=True):
        np.testing.assert_array_equal(ea.t, eb.t)
        np.testing.assert_array_equal(ea.states, eb.states)
        np.testing.assert_array_equal(ea.controls, eb.controls)
        assert ea.extras.keys() == eb.extras.keys()
        for k in ea.extras:
            np.testing.assert_array_equal(ea.extras[k], eb.extras[k])


# --------------------------------------------------------------------------------------
# happy paths
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", FORMATS)
def test_load_per_file_layout(tmp_path, fmt):
    frames = [_frame(20, seed=k, t0=k) for k in range(3)]
    ds = load_dataset(_per_file(tmp_path, frames, fmt), PENDULUM)
    assert len(ds) == 3
    assert ds.ids == ("episode_0", "episode_1", "episode_2")
    assert ds.state_names == ("q", "dq") and ds.control_names == ("tau",)
    ep = ds.episodes[1]
    assert ep.source == f"episode_1.{fmt}"
    np.testing.assert_array_equal(ep.t, frames[1]["t"].to_numpy())
    np.testing.assert_array_equal(ep.states, frames[1][["q", "dq"]].to_numpy())
    np.testing.assert_array_equal(ep.controls[:, 0], frames[1]["u"].to_numpy())
    np.testing.assert_array_equal(ep.extras["backlash"], frames[1]["backlash"].to_numpy())


@pytest.mark.parametrize("fmt", FORMATS)
def test_per_file_and_episode_column_layouts_agree(tmp_path, fmt):
    frames = [_frame(15 + k, seed=k, t0=3.0 * k) for k in range(4)]
    a = load_dataset(_per_file(tmp_path / "a", frames, fmt), PENDULUM)
    b = load_dataset(_with_column(tmp_path / "b", frames, fmt), PENDULUM)
    _assert_same_episodes(a, b)


def test_states_follow_model_order_not_schema_order(tmp_path):
    frames = [_frame(10)]
    folder = _per_file(tmp_path, frames, "csv", states={"dq": "dq", "q": "q"})
    ds = load_dataset(folder, PENDULUM)
    assert list(ds.schema.states) == ["q", "dq"]
    np.testing.assert_array_equal(ds.episodes[0].states, frames[0][["q", "dq"]].to_numpy())


def test_files_sorted_naturally(tmp_path):
    frames = [_frame(5, seed=k) for k in range(12)]
    ds = load_dataset(_per_file(tmp_path, frames, "csv"), PENDULUM)
    assert ds.ids == tuple(f"episode_{k}" for k in range(12))


def test_episode_column_keeps_order_of_appearance_and_integer_ids(tmp_path):
    frames = [_frame(6, seed=k) for k in range(3)]
    ds = load_dataset(_with_column(tmp_path, frames, "csv", ids=[7, 2, 5]), PENDULUM)
    assert ds.ids == ("7", "2", "5")
    # float-typed integral ids (e.g. from a CSV with a NaN elsewhere) read as "7", not "7.0"
    ds = load_dataset(_with_column(tmp_path / "f", frames, "parquet", ids=[7.0, 2.0, 5.0]),
                      PENDULUM)
    assert ds.ids == ("7", "2", "5")


def test_no_time_column_means_uniform_from_zero(tmp_path):
    frames = [_frame(8).drop(columns="t")]
    ds = load_dataset(_per_file(tmp_path, frames, "csv", time_column=None), PENDULUM)
    np.testing.assert_allclose(ds.episodes[0].t, TS * np.arange(8), rtol=0, atol=1e-15)


def test_default_files_are_all_csv_and_parquet_in_folder(tmp_path):
    _write(_frame(5, seed=0), tmp_path / "a.csv")
    _write(_frame(5, seed=1), tmp_path / "b.parquet")
    (tmp_path / "schema.json").write_text(json.dumps(_schema_dict()))
    ds = load_dataset(tmp_path, PENDULUM)
    assert ds.ids == ("a", "b")


def test_large_absolute_timestamps_pass_the_uniformity_check(tmp_path):
    frames = [_frame(50, t0=1.7e9)]
    ds = load_dataset(_per_file(tmp_path, frames, "parquet"), PENDULUM)
    assert len(ds.episodes[0]) == 50


def test_toml_schema_equals_json_schema(tmp_path):
    _write(_frame(10), tmp_path / "run.csv")
    (tmp_path / "schema.toml").write_text(
        'model = "pendulum"\nsample_time = 0.01\ntime_column = "t"\nfiles = ["run.csv"]\n'
        '[states]\nq = "q"\ndq = "dq"\n[controls]\ntau = "u"\n[extras]\nbacklash = "backlash"\n'
        '[units]\nq = "rad"\nt = "s"\n'
    )
    schema = DatasetSchema.load(tmp_path / "schema.toml")
    assert schema == DatasetSchema(**_schema_dict(files=("run.csv",),
                                                  units={"q": "rad", "t": "s"}))
    ds = load_dataset(tmp_path, PENDULUM)  # folder lookup finds schema.toml
    assert ds.ids == ("run",)


def test_schema_save_load_round_trip_and_no_temp_files(tmp_path):
    schema = DatasetSchema(**_schema_dict(episode_column="run", files=("a.csv", "b_*.parquet"),
                                          units={"tau": "N m"}, time_tolerance=1e-3))
    path = schema.save(tmp_path / "schema.json")
    assert DatasetSchema.load(path) == schema
    assert sorted(p.name for p in tmp_path.iterdir()) == ["schema.json"]


@pytest.mark.parametrize("fmt", FORMATS)
def test_save_load_round_trip_is_exact(tmp_path, fmt):
    frames = [_frame(12 + k, seed=k, t0=0.37 * k) for k in range(3)]
    ds = load_dataset(_per_file(tmp_path / "src", frames, fmt), PENDULUM)
    out = save_dataset(tmp_path / "out", ds)
    assert sorted(p.name for p in out.iterdir()) == ["episodes.parquet", "schema.json"]
    back = load_dataset(out, PENDULUM)
    _assert_same_episodes(ds, back)
    assert back.schema.episode_column == "episode" and back.schema.time_column == "t"
    assert back.schema.states == ds.schema.states


def test_save_bare_episodes_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    schema = DatasetSchema(**_schema_dict(time_column=None, extras={}))
    eps = [Episode(id=f"run {k}", t=0.5 + TS * np.arange(9), states=rng.normal(size=(9, 2)),
                   controls=rng.normal(size=(9, 1))) for k in range(2)]
    save_dataset(tmp_path, eps, schema)
    back = load_dataset(tmp_path, PENDULUM)
    _assert_same_episodes(Dataset(schema, tuple(eps)), back)


def test_save_rejects_nan_so_nothing_unloadable_is_written(tmp_path):
    schema = DatasetSchema(**_schema_dict(extras={}))
    x = np.zeros((5, 2))
    x[3, 1] = np.nan
    ep = Episode(id="e", t=TS * np.arange(5), states=x, controls=np.zeros((5, 1)))
    with pytest.raises(DataError, match=r"'e'.*column 'dq', row 3"):
        save_dataset(tmp_path / "out", [ep], schema)
    assert not (tmp_path / "out" / "episodes.parquet").exists()


def test_dataset_subset():
    schema = DatasetSchema(**_schema_dict(extras={}))
    eps = tuple(Episode(id=str(k), t=TS * np.arange(3), states=np.zeros((3, 2)),
                        controls=np.zeros((3, 1))) for k in range(4))
    ds = Dataset(schema, eps)
    sub = ds.subset(["3", "1"])
    assert sub.ids == ("3", "1") and sub.schema is schema
    with pytest.raises(KeyError, match="'9'"):
        ds.subset(["9"])


# --------------------------------------------------------------------------------------
# rejections: each writes a bad file and checks file, column and row in the message
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", FORMATS)
def test_missing_column(tmp_path, fmt):
    frames = [_frame(), _frame().drop(columns="dq")]
    with pytest.raises(DataError) as info:
        load_dataset(_per_file(tmp_path, frames, fmt), PENDULUM)
    msg = str(info.value)
    assert f"episode_1.{fmt}" in msg
    assert "'dq' (state 'dq')" in msg
    assert "available columns are ['t', 'q', 'u', 'backlash']" in msg


@pytest.mark.parametrize("fmt", FORMATS)
def test_missing_episode_column(tmp_path, fmt):
    folder = _with_column(tmp_path, [_frame()], fmt)
    (folder / "schema.json").write_text(
        json.dumps(_schema_dict(files=[f"all.{fmt}"], episode_column="run_id")))
    with pytest.raises(DataError, match=rf"all\.{fmt}'.*'run_id' \(episode id\)"):
        load_dataset(folder, PENDULUM)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_or_inf(tmp_path, fmt, bad):
    frames = [_frame(), _frame()]
    frames[1].loc[7, "dq"] = bad
    frames[1].loc[9, "u"] = np.nan  # a later row: the first offending row is reported
    with pytest.raises(DataError) as info:
        load_dataset(_per_file(tmp_path, frames, fmt), PENDULUM)
    msg = str(info.value)
    assert f"episode_1.{fmt}" in msg
    assert "column 'dq'" in msg
    assert "row 7" in msg
    assert "NaN and ±inf are not allowed" in msg
    if fmt == "csv":
        assert "line 9 of the CSV" in msg


@pytest.mark.parametrize("fmt", FORMATS)
def test_nan_with_episode_column_names_episode_and_rows(tmp_path, fmt):
    frames = [_frame(10, seed=0), _frame(10, seed=1, t0=5.0)]
    frames[1].loc[4, "backlash"] = np.nan
    with pytest.raises(DataError) as info:
        load_dataset(_with_column(tmp_path, frames, fmt), PENDULUM)
    msg = str(info.value)
    assert f"all.{fmt}" in msg and "column 'backlash'" in msg
    assert "row 14" in msg  # 0-based data row in the file
    assert "episode 'episode_1' row 4" in msg


def test_non_numeric_value(tmp_path):
    df = _frame().astype({"q": object})
    df.loc[5, "q"] = "abc"
    with pytest.raises(DataError, match=r"episode_0\.csv', column 'q', row 5.*'abc' is not a"):
        load_dataset(_per_file(tmp_path, [df], "csv"), PENDULUM)


@pytest.mark.parametrize("fmt", FORMATS)
def test_non_increasing_time(tmp_path, fmt):
    frames = [_frame()]
    frames[0].loc[5, "t"] = frames[0].loc[4, "t"]
    with pytest.raises(DataError) as info:
        load_dataset(_per_file(tmp_path, frames, fmt), PENDULUM)
    msg = str(info.value)
    assert f"episode_0.{fmt}" in msg and "column 't'" in msg and "row 5" in msg
    assert "does not increase" in msg


@pytest.mark.parametrize("fmt", FORMATS)
def test_non_uniform_time(tmp_path, fmt):
    frames = [_frame(), _frame()]
    frames[1].loc[9:, "t"] += 0.005
    with pytest.raises(DataError) as info:
        load_dataset(_per_file(tmp_path, frames, fmt), PENDULUM)
    msg = str(info.value)
    assert f"episode_1.{fmt}" in msg and "column 't'" in msg and "row 9" in msg
    assert "time step 0.015 s" in msg and "sample_time 0.01 s" in msg


def test_non_uniform_time_accepted_within_tolerance(tmp_path):
    frames = [_frame()]
    frames[0]["t"] += np.random.default_rng(0).uniform(-1e-5, 1e-5, size=20)
    folder = _per_file(tmp_path, frames, "csv")
    with pytest.raises(DataError, match="time step"):
        load_dataset(folder, PENDULUM)
    folder = _per_file(tmp_path / "tol", frames, "csv", time_tolerance=0.01)
    assert len(load_dataset(folder, PENDULUM).episodes[0]) == 20


def test_time_restarting_inside_episode_column_file(tmp_path):
    frames = [_frame(10, seed=0), _frame(10, seed=1)]  # both start at t = 0
    folder = _with_column(tmp_path, frames, "csv", ids=["a", "a"])
    with pytest.raises(DataError, match=r"all\.csv', column 't', row 10 .*episode 'a' row 10.*"
                                        r"does not increase"):
        load_dataset(folder, PENDULUM)


@pytest.mark.parametrize("fmt", FORMATS)
def test_episode_too_short(tmp_path, fmt):
    frames = [_frame(30), _frame(5), _frame(8)]
    with pytest.raises(DataError) as info:
        load_dataset(_per_file(tmp_path, frames, fmt), PENDULUM, min_length=10)
    msg = str(info.value)
    assert f"episode_1.{fmt}" in msg and "episode 'episode_1'" in msg
    assert "5 samples" in msg and "at least 10" in msg
    assert "1 other episode(s)" in msg


def test_schema_not_matching_model(tmp_path):
    folder = _per_file(tmp_path, [_frame()], "csv", states={"q": "q", "omega": "dq"})
    with pytest.raises(DataError) as info:
        load_dataset(folder, PENDULUM)
    msg = str(info.value)
    assert "schema.json" in msg
    assert "missing ['dq']" in msg and "unknown ['omega']" in msg
    assert "expects states ['q', 'dq']" in msg


def test_check_against_controls():
    schema = DatasetSchema(**_schema_dict(controls={"u": "u"}))
    with pytest.raises(DataError, match=r"controls: missing \['tau'\] and unknown \['u'\]"):
        schema.check_against(PENDULUM)
    DatasetSchema(**_schema_dict()).check_against(PENDULUM)


def test_no_files_matched(tmp_path):
    (tmp_path / "schema.json").write_text(json.dumps(_schema_dict(files=["run_*.csv"])))
    with pytest.raises(DataError, match=r"pattern 'run_\*\.csv' in 'files' matched no file"):
        load_dataset(tmp_path, PENDULUM)
    (tmp_path / "schema.json").write_text(json.dumps(_schema_dict()))
    with pytest.raises(DataError, match="no data files matched"):
        load_dataset(tmp_path, PENDULUM)


@pytest.mark.parametrize("fmt", FORMATS)
def test_unreadable_file(tmp_path, fmt):
    folder = _per_file(tmp_path, [_frame()], fmt)
    (folder / f"episode_1.{fmt}").write_bytes(b"\x00\x01garbage\xff" if fmt == "parquet"
                                               else b"")
    with pytest.raises(DataError, match=rf"cannot read file '.*episode_1\.{fmt}'"):
        load_dataset(folder, PENDULUM)


def test_unsupported_extension(tmp_path):
    (tmp_path / "run.txt").write_text("t,q\n0,0\n")
    (tmp_path / "schema.json").write_text(json.dumps(_schema_dict(files=["run.txt"])))
    with pytest.raises(DataError, match=r"run\.txt': unsupported file type"):
        load_dataset(tmp_path, PENDULUM)


@pytest.mark.parametrize("fmt", FORMATS)
def test_duplicate_episode_ids_across_files(tmp_path, fmt):
    a = pd.concat([_frame(5).assign(run=1), _frame(5).assign(run=2)], ignore_index=True)
    b = _frame(5).assign(run=2)
    _write(a, tmp_path / f"a.{fmt}")
    _write(b, tmp_path / f"b.{fmt}")
    (tmp_path / "schema.json").write_text(json.dumps(_schema_dict(episode_column="run")))
    with pytest.raises(DataError, match=rf"duplicate episode id '2'.*a\.{fmt}'.*b\.{fmt}'"):
        load_dataset(tmp_path, PENDULUM)


def test_non_contiguous_episode(tmp_path):
    frames = [_frame(4, seed=0), _frame(4, seed=1), _frame(4, seed=2, t0=1.0)]
    folder = _with_column(tmp_path, frames, "csv", ids=[1, 2, 1])
    with pytest.raises(DataError, match=r"all\.csv', column 'run'.*episode '1' are not contig"
                                        r".*row 0 and again at row 8"):
        load_dataset(folder, PENDULUM)


def test_missing_episode_id(tmp_path):
    folder = _with_column(tmp_path, [_frame(6)], "parquet", ids=["x"])
    df = pd.read_parquet(folder / "all.parquet")
    df.loc[3, "run"] = None
    df.to_parquet(folder / "all.parquet", index=False)
    with pytest.raises(DataError, match=r"column 'run', row 3: the episode id is missing"):
        load_dataset(folder, PENDULUM)


def test_empty_data_file(tmp_path):
    folder = _per_file(tmp_path, [_frame(), _frame(0)], "csv")
    with pytest.raises(DataError, match=r"episode_1\.csv' has no data rows"):
        load_dataset(folder, PENDULUM)


# --------------------------------------------------------------------------------------
# implausible values: warned about by default, rejected with strict=True
# --------------------------------------------------------------------------------------
def test_spike_warns_naming_file_column_row_and_value(tmp_path):
    frames = [_frame(), _frame(seed=1)]
    frames[1].loc[6, "dq"] = 1e12
    folder = _per_file(tmp_path, frames, "csv")
    with pytest.warns(DataWarning) as record:
        ds = load_dataset(folder, PENDULUM)
    assert len(record) == 1
    msg = str(record[0].message)
    assert "episode_1.csv', column 'dq', row 6 (0-based data row; line 8 of the CSV)" in msg
    assert "value 1000000000000.0" in msg and "clean the log" in msg and "strict=True" in msg
    assert ds.episodes[1].states[6, 1] == 1e12  # the warning changes nothing


@pytest.mark.parametrize("fmt", FORMATS)
def test_spike_is_rejected_with_strict(tmp_path, fmt):
    frames = [_frame(150, seed=0), _frame(150, seed=1, t0=5.0)]
    frames[1].loc[3, "u"] = -1e12
    frames[1].loc[8, "u"] = 5e11
    with pytest.raises(DataError) as info:
        load_dataset(_with_column(tmp_path, frames, fmt), PENDULUM, strict=True)
    msg = str(info.value)
    assert f"all.{fmt}', column 'u', row 153" in msg and "episode 'episode_1' row 3" in msg
    assert "value -1000000000000.0" in msg and "1 later row(s)" in msg
    assert "clean the log" in msg


def test_clean_log_with_mostly_zero_channels_does_not_warn(tmp_path):
    frames = [_frame(400, seed=k, t0=5.0 * k) for k in range(2)]
    for df in frames:
        df["backlash"] = 0.0  # e.g. the no-backlash simulator: an all-zero extra
        df["u"] = 0.0  # an idle control: nonzero in < 1 % of the rows, of different sizes
        df.loc[[20, 90, 150], "u"] = [1e-3, 0.4, 2.0]
        df["q"] *= 30.0  # angles of tens of radians
    folder = _per_file(tmp_path, frames, "parquet")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_dataset(folder, PENDULUM, strict=True)
        load_dataset(folder, PENDULUM)
    # the same mostly-zero control with a spike is still caught
    frames[0].loc[120, "u"] = 1e12
    with pytest.raises(DataError, match=r"episode_0\.parquet', column 'u', row 120.*mostly zero"):
        load_dataset(_per_file(tmp_path / "spike", frames, "parquet"), PENDULUM, strict=True)


# --------------------------------------------------------------------------------------
# schema validation
# --------------------------------------------------------------------------------------
def test_unknown_schema_key(tmp_path):
    d = _schema_dict()
    d["sampletime"] = d.pop("sample_time")
    (tmp_path / "schema.json").write_text(json.dumps(d))
    with pytest.raises(DataError) as info:
        load_dataset(tmp_path, PENDULUM)
    msg = str(info.value)
    assert "schema.json" in msg and "unknown schema key(s) ['sampletime']" in msg
    assert "'sample_time'" in msg and "'episode_column'" in msg


def test_missing_schema_key(tmp_path):
    d = _schema_dict()
    del d["controls"]
    (tmp_path / "schema.json").write_text(json.dumps(d))
    with pytest.raises(DataError, match=r"missing required schema key\(s\) \['controls'\]"):
        DatasetSchema.load(tmp_path)


@pytest.mark.parametrize(("changes", "pattern"), [
    ({"sample_time": 0}, "'sample_time' must be a finite number > 0"),
    ({"sample_time": "0.01"}, "'sample_time' must be a number"),
    ({"states": {}}, "'states' is empty"),
    ({"states": ["q", "dq"]}, "'states' must be a mapping"),
    ({"controls": {"tau": 3}}, "column for 'tau' must be a non-empty string"),
    ({"extras": {"q": "backlash"}}, "'q' appears in both 'states' and 'extras'"),
    ({"episode_column": "t"}, "both 't'"),
    ({"time_column": "q"}, "column 'q' is the time_column and also the column of state 'q'"),
    ({"units": {"x": "m"}}, r"unknown channels \['x'\]"),
    ({"time_tolerance": -1}, "'time_tolerance' must be a number >= 0"),
    ({"files": [1]}, "'files' must be a list"),
])
def test_invalid_schema_values(changes, pattern):
    with pytest.raises(DataError, match=pattern):
        DatasetSchema(**_schema_dict(**changes))


def test_invalid_json_and_both_schema_files(tmp_path):
    (tmp_path / "schema.json").write_text("{not json")
    with pytest.raises(DataError, match="schema file '.*schema.json' is not valid JSON"):
        DatasetSchema.load(tmp_path)
    (tmp_path / "schema.toml").write_text("")
    with pytest.raises(DataError, match="holds both"):
        load_dataset(tmp_path, PENDULUM)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="holds no schema file"):
        load_dataset(tmp_path / "empty", PENDULUM)
    with pytest.raises(DataError, match="does not exist"):
        load_dataset(tmp_path / "missing", PENDULUM)


def _planned_episodes(n_episodes=2, steps=30, horizon=7, nu=2):
    from hypermpc.data import Episode

    rng = np.random.default_rng(3)
    return [Episode(str(k), np.arange(steps) * 0.01, rng.normal(size=(steps, 2)),
                    rng.normal(size=(steps, nu)), {"hidden": rng.normal(size=steps)},
                    planned=rng.normal(size=(steps, horizon, nu)))
            for k in range(n_episodes)]


def test_planned_controls_round_trip_in_the_loaded_schemas_control_order(tmp_path):
    from hypermpc.data import PLANNED_FILE, DatasetSchema, load_dataset, save_dataset
    from hypermpc.models import DynamicsModel, Parameter, Variable

    model = DynamicsModel(name="two_inputs", states=(Variable("a", "m"), Variable("b", "m")),
                          controls=(Variable("u1", "N"), Variable("u2", "N")),
                          parameters=(Parameter("k", "-", 1.0),),
                          dynamics=lambda ops, x, u, th: ops.stack([u[0], u[1]]))
    episodes = _planned_episodes()
    # the schema lists the controls in the other order than the model
    schema = DatasetSchema(model="two_inputs", sample_time=0.01, states={"a": "a", "b": "b"},
                           controls={"u2": "u2", "u1": "u1"}, extras={"hidden": "hidden"})
    save_dataset(tmp_path / "d", episodes, schema)
    assert (tmp_path / "d" / PLANNED_FILE).is_file()
    loaded = load_dataset(tmp_path / "d", model)
    for saved, back in zip(episodes, loaded, strict=True):
        np.testing.assert_array_equal(back.controls, saved.controls[:, ::-1])
        np.testing.assert_array_equal(back.planned, saved.planned[:, :, ::-1])  # float32
    # saving data without plans into the folder removes the plans of the data it replaces
    save_dataset(tmp_path / "d", [dataclasses.replace(e, planned=None) for e in episodes],
                 schema)
    assert not (tmp_path / "d" / PLANNED_FILE).exists()
    assert all(e.planned is None for e in load_dataset(tmp_path / "d", model))


def test_plans_of_some_episodes_round_trip_and_plans_of_the_wrong_shape_are_refused(tmp_path):
    from hypermpc.data import DataError, DatasetSchema, Episode, load_dataset, save_dataset
    from hypermpc.models import DynamicsModel, Parameter, Variable

    model = DynamicsModel(name="m", states=(Variable("a", "m"), Variable("b", "m")),
                          controls=(Variable("u", "N"),), parameters=(Parameter("k", "-", 1.0),),
                          dynamics=lambda ops, x, u, th: ops.stack([u[0], u[0]]))
    episodes = _planned_episodes(nu=1)
    schema = DatasetSchema(model="m", sample_time=0.01, states={"a": "a", "b": "b"},
                           controls={"u": "u"}, extras={"hidden": "hidden"})
    # a closed-loop log beside open-loop data (hypermpc improve's training sets)
    save_dataset(tmp_path / "d", [episodes[0], dataclasses.replace(episodes[1],
                                                                  planned=None)], schema)
    first, second = load_dataset(tmp_path / "d", model)
    np.testing.assert_array_equal(first.planned, episodes[0].planned.astype(np.float32))
    assert second.planned is None
    with pytest.raises(DataError, match=r"planned must have shape \[T=30, H, nu=1\]"):
        Episode("x", np.arange(30) * 0.01, np.zeros((30, 2)), np.zeros((30, 1)),
                planned=np.zeros((29, 5, 1)))
