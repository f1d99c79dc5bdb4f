"""The real F1TENTH logs: schema, loader checks, windows inside runs, fixed split."""

from __future__ import annotations

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from hypermpc.data import DataError, make_windows
from hypermpc.models import SINGLE_TRACK
from hypermpc.systems.f1tenth import (
    F1TENTH_HISTORY,
    F1TENTH_HORIZON,
    F1TENTH_SPLIT,
    F1TENTH_STRIDE,
    f1tenth_schema,
    load_f1tenth,
)

# from ../shared/data/README.md
README_RUN_IDS = ["2", "21", "29", "37", "45", "60", "77", "85", "96", "104", "111", "132",
                  "134", "141", "167"]
README_ROWS = 19_715


@pytest.fixture(scope="module")
def csv_path(f1tenth_csv) -> Path:
    return f1tenth_csv


@pytest.fixture(scope="module")
def dataset(csv_path):
    return load_f1tenth(csv_path)


@pytest.fixture(scope="module")
def raw(csv_path) -> pd.DataFrame:
    return pd.read_csv(csv_path)


def _copy_runs(src: Path, dst: Path, runs: list[str], drop: tuple[str, int] | None = None,
               header: str | None = None) -> list[int]:
    """Copy the header and the lines of some runs verbatim, optionally without one row.

    Args:
        drop: ``(run_id, k)``: leave out row ``k`` (0-based, within that run).
        header: replacement header line.

    Returns:
        The number of rows written per run, in the order of ``runs``.
    """
    lines = src.read_text().splitlines(keepends=True)
    out = [header + "\n" if header is not None else lines[0]]
    seen = {r: 0 for r in runs}
    written = {r: 0 for r in runs}
    for line in lines[1:]:
        run = line.rstrip("\n").rsplit(",", 1)[1]
        if run not in seen:
            continue
        k = seen[run]
        seen[run] += 1
        if drop is not None and (run, k) == drop:
            continue
        out.append(line)
        written[run] += 1
    dst.write_text("".join(out))
    return [written[r] for r in runs]


# --- schema and loading -----------------------------------------------------------------
def test_schema_of_the_real_file(csv_path):
    schema = f1tenth_schema(csv_path)
    assert schema.time_column == "Unnamed: 0"  # pandas' name for the empty first header
    assert schema.episode_column == "run_id"
    assert schema.sample_time == 0.01
    assert schema.states == {"v_x": "v_x", "v_y": "v_y", "r": "r"}
    assert schema.controls == {"omega": "omega_wheels", "delta": "delta"}
    assert set(schema.extras) == {"x", "y", "yaw", "Iq", "friction"}
    assert schema.files == (str(csv_path.resolve()),)
    assert schema.units["Unnamed: 0"] == "s" and schema.units["omega"] == "m/s"
    schema.check_against(SINGLE_TRACK)


def test_loads_15_runs_with_the_readme_ids(dataset, raw):
    assert list(dataset.ids) == README_RUN_IDS
    assert sum(len(ep) for ep in dataset) == README_ROWS == len(raw)
    assert all(873 <= len(ep) <= 1495 for ep in dataset)
    for ep in dataset:
        rows = raw[raw["run_id"].astype(str) == ep.id]
        np.testing.assert_array_equal(ep.states, rows[["v_x", "v_y", "r"]].to_numpy())
        np.testing.assert_array_equal(ep.controls, rows[["omega_wheels", "delta"]].to_numpy())
        np.testing.assert_array_equal(ep.t, rows["Unnamed: 0"].to_numpy())
        np.testing.assert_array_equal(ep.extras["friction"], 0.8)
        assert np.abs(np.diff(ep.t) - 0.01).max() < 1e-12


def test_nominal_model_is_finite_on_every_logged_sample(dataset):
    x = jnp.asarray(np.concatenate([ep.states for ep in dataset]))
    u = jnp.asarray(np.concatenate([ep.controls for ep in dataset]))
    th = jnp.asarray(SINGLE_TRACK.nominal)
    xdot = jax.jit(jax.vmap(SINGLE_TRACK.f_jax, in_axes=(0, 0, None)))(x, u, th)
    assert np.all(np.isfinite(np.asarray(xdot)))


def test_rejects_a_gap_in_time_inside_a_run(csv_path, tmp_path):
    bad = tmp_path / "gap.csv"
    n = _copy_runs(csv_path, bad, ["2", "21", "29"], drop=("21", 300))
    assert n[1] == 1272 - 1
    with pytest.raises(DataError) as err:
        load_f1tenth(bad)
    msg = str(err.value)
    row = n[0] + 300  # first row after the gap, 0-based data row of the copy
    assert f"'{bad.resolve()}'" in msg
    assert "column 'Unnamed: 0'" in msg
    assert re.search(rf"\brow {row}\b", msg) and "episode '21' row 300" in msg
    assert "time step 0.02" in msg


def test_a_trimmed_copy_without_gaps_loads(csv_path, tmp_path):
    good = tmp_path / "good.csv"
    n = _copy_runs(csv_path, good, ["45", "104"], header="t,x,y,yaw,v_x,v_y,r,omega_wheels,"
                   "friction,delta,Iq,run_id")
    ds = load_f1tenth(good)  # a named first column is taken as the time, too
    assert list(ds.ids) == ["45", "104"] and [len(ep) for ep in ds] == n
    assert ds.schema.time_column == "t"


def test_rejects_a_file_without_time_column(raw, tmp_path):
    bad = tmp_path / "no_time.csv"
    raw[raw["run_id"] == 2].drop(columns="Unnamed: 0").to_csv(bad, index=False)
    with pytest.raises(DataError, match="first column must hold the time"):
        f1tenth_schema(bad)


def test_rejects_runs_shorter_than_one_window(csv_path):
    with pytest.raises(DataError, match="episode '77': 873 samples, but at least 900"):
        load_f1tenth(csv_path, min_length=900)


# --- windows ------------------------------------------------------------------------------
def test_windows_never_span_two_runs(dataset, raw):
    h, H, s = F1TENTH_HISTORY, F1TENTH_HORIZON, F1TENTH_STRIDE
    w = make_windows(dataset, h, H, s)
    counts = np.bincount(w.episode, minlength=len(dataset))
    assert list(counts) == [(len(ep) - h - H) // s + 1 for ep in dataset]

    # each window equals a contiguous block of its own episode's arrays ...
    for e, ep in enumerate(dataset):
        sel = np.flatnonzero(w.episode == e)
        i = w.start[sel]
        assert i.min() == h and i.max() + H <= len(ep)
        hist = i[:, None] + np.arange(-h, 0)[None, :]
        fut = i[:, None] + np.arange(H)[None, :]
        np.testing.assert_array_equal(w.history_states[sel], ep.states[hist])
        np.testing.assert_array_equal(w.history_controls[sel], ep.controls[hist])
        np.testing.assert_array_equal(w.states[sel], ep.states[fut])
        np.testing.assert_array_equal(w.controls[sel], ep.controls[fut])

    # ... and, in the raw file, of rows that all carry that episode's run_id
    offset = np.cumsum([0] + [len(ep) for ep in dataset])[:-1]
    rows = offset[w.episode][:, None] + w.start[:, None] + np.arange(-h, H)[None, :]
    run_ids = raw["run_id"].astype(str).to_numpy()[rows]
    expected = np.asarray(dataset.ids, dtype=object)[w.episode]
    assert np.all(run_ids == expected[:, None])
    vx = raw["v_x"].to_numpy()[rows]
    np.testing.assert_array_equal(vx[:, :h], w.history_states[..., 0])
    np.testing.assert_array_equal(vx[:, h:], w.states[..., 0])


# --- fixed split --------------------------------------------------------------------------
def test_fixed_split_is_disjoint_and_covers_all_runs():
    parts = [set(F1TENTH_SPLIT[k]) for k in ("train", "val", "test")]
    assert [len(p) for p in parts] == [10, 2, 3]
    assert sum(len(F1TENTH_SPLIT[k]) for k in F1TENTH_SPLIT) == 15  # no repeats
    assert not (parts[0] & parts[1]) and not (parts[0] & parts[2]) and not (parts[1] & parts[2])
    assert set().union(*parts) == set(README_RUN_IDS)
    assert parts[1] == {"29", "134"} and parts[2] == {"45", "104", "167"}


def test_fixed_split_selects_loaded_episodes(dataset):
    for name, ids in F1TENTH_SPLIT.items():
        sub = dataset.subset(ids)
        assert list(sub.ids) == ids, name
