"""Episode splits and history/horizon windows (hypermpc.data.windows)."""

from __future__ import annotations

import numpy as np
import pytest

from hypermpc.data import DataError, Dataset, DatasetSchema, Episode, make_windows, split_episodes

TS = 0.01
LENGTHS = (30, 17, 25, 11, 40, 12)  # 11: too short for one window of 5 + 7


def _encoded_episodes(lengths=LENGTHS) -> list[Episode]:
    """Values encode (episode e, sample k): state 0 = 1000 e + k, control = 1000 e + k + 0.5."""
    eps = []
    for e, n in enumerate(lengths):
        code = 1000.0 * e + np.arange(n)
        eps.append(Episode(
            id=f"ep{e}",
            t=TS * np.arange(n),
            states=np.stack([code, -code], axis=1),
            controls=(code + 0.5)[:, None],
            extras={"e": np.full(n, float(e)), "k": np.arange(n, dtype=float)},
        ))
    return eps


def _decode(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.floor(values / 1000.0).astype(int), np.floor(values % 1000.0).astype(int)


@pytest.mark.parametrize(("history", "horizon", "stride"), [(5, 7, 3), (1, 1, 1), (0, 4, 2),
                                                            (10, 2, 5)])
def test_windows_stay_inside_one_episode_and_history_excludes_i(history, horizon, stride):
    eps = _encoded_episodes()
    w = make_windows(eps, history, horizon, stride)
    assert w.history == history and w.horizon == horizon
    assert w.history_states.shape == (len(w), history, 2)
    assert w.history_controls.shape == (len(w), history, 1)
    assert w.controls.shape == (len(w), horizon, 1)
    assert w.states.shape == (len(w), horizon, 2)
    assert w.extras["e"].shape == (len(w), horizon)
    assert w.history_extras["k"].shape == (len(w), history)

    i = w.start[:, None]
    for arr, offset in ((w.states[..., 0], 0.0), (w.controls[..., 0], 0.5)):
        e, k = _decode(arr - offset)
        assert np.all(e == w.episode[:, None])  # never another episode
        np.testing.assert_array_equal(k, i + np.arange(horizon))  # rows [i, i + H)
    np.testing.assert_array_equal(w.states[..., 1], -w.states[..., 0])
    for arr, offset in ((w.history_states[..., 0], 0.0), (w.history_controls[..., 0], 0.5)):
        e, k = _decode(arr - offset)
        assert np.all(e == w.episode[:, None])
        np.testing.assert_array_equal(k, i + np.arange(-history, 0))  # rows [i - T_o, i)
    if history:
        np.testing.assert_array_equal(w.history_states[:, -1, 0] + 1, w.states[:, 0, 0])
    np.testing.assert_array_equal(w.extras["e"], np.broadcast_to(w.episode[:, None],
                                                                 w.extras["e"].shape))
    np.testing.assert_array_equal(w.history_extras["k"], i + np.arange(-history, 0))
    # every sample index in range, windows within each episode ordered by i
    lengths = np.array(LENGTHS)[w.episode]
    assert np.all(w.start - history >= 0) and np.all(w.start + horizon <= lengths)
    assert np.all(np.diff(w.episode) >= 0)


@pytest.mark.parametrize(("history", "horizon", "stride"), [(5, 7, 3), (5, 7, 1), (0, 4, 2)])
def test_window_counts_per_episode(history, horizon, stride):
    w = make_windows(_encoded_episodes(), history, horizon, stride)
    for e, n in enumerate(LENGTHS):
        expected = list(range(history, n - horizon + 1, stride))
        np.testing.assert_array_equal(w.start[w.episode == e], expected)
    # the last possible window (i = len - H) is included when the stride lands on it
    w = make_windows(_encoded_episodes((12,)), history=5, horizon=7, stride=1)
    assert len(w) == 1 and w.start[0] == 5


def test_paper_pendulum_window_count():
    ep = _encoded_episodes((1000,))
    assert len(make_windows(ep, history=50, horizon=250, stride=5)) == 141


def test_make_windows_accepts_a_dataset_and_take():
    eps = tuple(_encoded_episodes())
    schema = DatasetSchema(model="pendulum", sample_time=TS, states={"q": "q", "dq": "dq"},
                           controls={"tau": "u"}, extras={"e": "e", "k": "k"})
    w = make_windows(Dataset(schema, eps), 5, 7, 3)
    sub = w.take([3, 0])
    assert len(sub) == 2
    np.testing.assert_array_equal(sub.states, w.states[[3, 0]])
    np.testing.assert_array_equal(sub.start, w.start[[3, 0]])
    np.testing.assert_array_equal(sub.extras["k"], w.extras["k"][[3, 0]])
    mask = w.episode == 2
    assert len(w.take(mask)) == mask.sum()
    assert len(w.take(slice(0, 4))) == 4


def test_make_windows_errors():
    eps = _encoded_episodes((10, 8))
    with pytest.raises(DataError, match="no episode is long enough.*5 \\+ horizon 7 = 12"):
        make_windows(eps, 5, 7, 1)
    with pytest.raises(DataError, match="stride must be an integer >= 1"):
        make_windows(eps, 2, 2, 0)
    with pytest.raises(DataError, match="horizon must be an integer >= 1"):
        make_windows(eps, 2, 0, 1)
    with pytest.raises(DataError, match="history must be an integer >= 0"):
        make_windows(eps, -1, 2, 1)
    with pytest.raises(DataError, match="no episodes"):
        make_windows([], 1, 1, 1)


# --------------------------------------------------------------------------------------
# splits
# --------------------------------------------------------------------------------------
def test_split_360_episodes_gives_252_72_36_disjoint_and_complete():
    ids = [f"episode_{k}" for k in range(360)]
    train, val, test = split_episodes(ids, (0.7, 0.2, 0.1), seed=42)
    assert (len(train), len(val), len(test)) == (252, 72, 36)
    assert not (set(train) & set(val) or set(train) & set(test) or set(val) & set(test))
    assert sorted(train + val + test) == sorted(ids)
    assert train != ids[:252]  # actually shuffled


def test_split_is_seeded_and_reproducible():
    ids = [str(k) for k in range(50)]
    assert split_episodes(ids, seed=3) == split_episodes(ids, seed=3)
    assert split_episodes(ids, seed=3) != split_episodes(ids, seed=4)
    train, val, test = split_episodes(ids)
    assert (len(train), len(val), len(test)) == (35, 10, 5)


def test_split_errors_and_edge_cases():
    with pytest.raises(DataError, match="validation split would be empty"):
        split_episodes(["a", "b", "c"])
    with pytest.raises(DataError, match="summing to 1"):
        split_episodes(["a", "b", "c"], (0.5, 0.2, 0.2))
    with pytest.raises(DataError, match="more than once"):
        split_episodes(["a", "b", "a"], (0.4, 0.3, 0.3))
    # a zero fraction is allowed to give an empty split
    train, val, test = split_episodes([str(k) for k in range(10)], (0.8, 0.2, 0.0))
    assert (len(train), len(val), len(test)) == (8, 2, 0)
