"""Episode splits and training/evaluation windows (history + horizon).

A window with "current" sample index ``i`` of an episode holds (as in the authors' code; the
history ends one sample before the present, as in the paper's Algorithm 1):

* history: rows ``[i - history, i)`` — sample ``i`` itself is **not** included;
* horizon: rows ``[i, i + horizon)`` of states and controls; ``states[:, 0]`` is the
  rollout's initial state and ``controls[:, k]`` is applied from step ``k`` to ``k + 1``.

``i`` runs from ``history`` to ``len(episode) - horizon`` inclusive in steps of ``stride``,
so every sample of a window lies inside one episode. (The reference code stops one window
earlier, at ``len - horizon - 1``; that loses the last window for no reason.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from hypermpc.data.loading import Dataset, Episode
from hypermpc.data.schema import DataError

__all__ = ["split_counts", "split_episodes", "Windows", "make_windows", "FutureControls",
           "concat_windows"]


def split_counts(n: int, fractions: Sequence[float] = (0.7, 0.2, 0.1)
                 ) -> tuple[int, int, int]:
    """Episodes per split for ``n`` episodes: ``floor(f0·n)``, ``floor(f1·n)``, the rest."""
    # round() guards against 0.7 * 360 == 251.99999999999997
    n_train = math.floor(round(float(fractions[0]) * n, 9))
    n_val = math.floor(round(float(fractions[1]) * n, 9))
    return n_train, n_val, n - n_train - n_val


def split_episodes(ids: Sequence[str], fractions: Sequence[float] = (0.7, 0.2, 0.1),
                   seed: int = 0) -> tuple[list[str], list[str], list[str]]:
    """Split episode ids into train/validation/test by a seeded random permutation.

    The counts are ``floor(f0 * N)``, ``floor(f1 * N)`` and the rest (360 episodes with
    0.7/0.2/0.1 give 252/72/36). The result depends on the order of ``ids`` and on ``seed``
    only.

    Args:
        ids: episode ids (unique), e.g. ``dataset.ids``.
        fractions: three fractions >= 0 summing to 1 (train, validation, test).
        seed: seed of the permutation.

    Returns:
        ``(train_ids, val_ids, test_ids)``, each in permuted order.

    Raises:
        DataError: if the fractions are invalid, ids repeat, or (for N >= 3) a split with a
            positive fraction would be empty.
    """
    ids = list(ids)
    fr = [float(f) for f in fractions]
    if len(fr) != 3 or any(not math.isfinite(f) or f < 0 for f in fr) \
            or abs(sum(fr) - 1.0) > 1e-9:
        raise DataError(
            f"fractions must be three numbers >= 0 summing to 1 (train, val, test), "
            f"got {tuple(fractions)}"
        )
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise DataError(f"split_episodes: episode id {dup!r} appears more than once")
    n = len(ids)
    counts = split_counts(n, fr)
    n_train, n_val = counts[0], counts[1]
    if n >= 3:
        names = ("train", "validation", "test")
        for name, f, c in zip(names, fr, counts, strict=True):
            if f > 0 and c == 0:
                raise DataError(
                    f"split_episodes: the {name} split would be empty ({n} episodes, fractions "
                    f"{tuple(fr)} give counts {counts}); use more episodes or larger fractions"
                )
    perm = np.random.default_rng(seed).permutation(n)
    shuffled = [ids[k] for k in perm]
    return (shuffled[:n_train], shuffled[n_train:n_train + n_val],
            shuffled[n_train + n_val:])


@dataclass(frozen=True, eq=False)
class Windows:
    """A batch of windows cut from episodes (float64 arrays; the trainer casts).

    Attributes:
        history_states: ``[N, T_o, nx]`` states at rows ``[i - T_o, i)``.
        history_controls: ``[N, T_o, nu]`` controls at rows ``[i - T_o, i)``.
        controls: ``[N, H, nu]`` controls at rows ``[i, i + H)`` (planned / applied).
        states: ``[N, H, nx]`` ground-truth states at rows ``[i, i + H)``; ``states[:, 0]``
            is the rollout's initial state.
        extras: extra channels over the horizon, each ``[N, H]``.
        episode: ``[N]`` int, index of the source episode in the dataset/sequence.
        start: ``[N]`` int, the sample index ``i`` of the first horizon sample.
        history_extras: extra channels over the history, each ``[N, T_o]``.

    Raises:
        DataError: if the shapes are inconsistent.
    """

    history_states: np.ndarray
    history_controls: np.ndarray
    controls: np.ndarray
    states: np.ndarray
    extras: dict[str, np.ndarray]
    episode: np.ndarray
    start: np.ndarray
    history_extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        hx, hu, u, x = self.history_states, self.history_controls, self.controls, self.states
        if not all(a.ndim == 3 for a in (hx, hu, u, x)):
            raise DataError("Windows: history/horizon arrays must be 3-D [N, time, channels]")
        n, t_o, nx = hx.shape
        h, nu = u.shape[1], u.shape[2]
        expect = {"history_controls": (hu, (n, t_o, nu)), "states": (x, (n, h, nx)),
                  "episode": (self.episode, (n,)), "start": (self.start, (n,))}
        expect.update({f"extras[{k!r}]": (v, (n, h)) for k, v in self.extras.items()})
        expect.update({f"history_extras[{k!r}]": (v, (n, t_o))
                       for k, v in self.history_extras.items()})
        for name, (arr, shape) in expect.items():
            if arr.shape != shape:
                raise DataError(f"Windows: {name} has shape {arr.shape}, expected {shape}")

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def history(self) -> int:
        """History length T_o [samples]."""
        return int(self.history_states.shape[1])

    @property
    def horizon(self) -> int:
        """Horizon length H [samples]."""
        return int(self.states.shape[1])

    def take(self, indices: np.ndarray | Sequence[int] | slice) -> Windows:
        """Select windows.

        Args:
            indices: integer indices, a boolean mask ``[N]`` or a slice.

        Returns:
            A new :class:`Windows` holding the selected windows (copies for index arrays).
        """
        idx = indices if isinstance(indices, slice) else np.asarray(indices)
        return Windows(
            history_states=self.history_states[idx],
            history_controls=self.history_controls[idx],
            controls=self.controls[idx],
            states=self.states[idx],
            extras={k: v[idx] for k, v in self.extras.items()},
            episode=self.episode[idx],
            start=self.start[idx],
            history_extras={k: v[idx] for k, v in self.history_extras.items()},
        )


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise DataError(f"make_windows: {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


class FutureControls(StrEnum):
    """Which controls a window's horizon holds.

    ``APPLIED``: the controls applied over the horizon (every dataset). ``PLANNED``: the
    planned controls the predictor was given at the window's first horizon sample
    (closed-loop logs, :attr:`~hypermpc.data.Episode.planned`): a predictor trained on them
    learns what happens to the plans it is actually given, not to the controls applied.
    """

    APPLIED = "applied"
    PLANNED = "planned"


def make_windows(dataset_or_episodes: Dataset | Sequence[Episode], history: int, horizon: int,
                 stride: int, future: FutureControls = FutureControls.APPLIED) -> Windows:
    """Cut every episode into windows; no window spans two episodes.

    For each episode, the current index ``i`` runs over
    ``range(history, len(episode) - horizon + 1, stride)``; episodes shorter than
    ``history + horizon`` give no window.

    Args:
        dataset_or_episodes: a :class:`Dataset` or a sequence of :class:`Episode` (same
            channels in each).
        history: history length T_o [samples], >= 0.
        horizon: horizon length H [samples], >= 1.
        stride: step between consecutive windows' ``i`` [samples], >= 1.
        future: the horizon's controls: applied, or the plans of a closed-loop log.

    Returns:
        The windows, grouped by episode in input order, ``i`` increasing within an episode.

    Raises:
        DataError: for invalid arguments, episodes with different channels, or when no
            episode is long enough for a single window.
    """
    history = _check_int("history", history, 0)
    horizon = _check_int("horizon", horizon, 1)
    stride = _check_int("stride", stride, 1)
    episodes = tuple(dataset_or_episodes)
    if not episodes:
        raise DataError("make_windows: no episodes given")
    nx, nu = episodes[0].states.shape[1], episodes[0].controls.shape[1]
    extra_names = tuple(episodes[0].extras)
    for ep in episodes:
        if ep.states.shape[1] != nx or ep.controls.shape[1] != nu \
                or set(ep.extras) != set(extra_names):
            raise DataError(
                f"make_windows: episode {ep.id!r} has different channels than episode "
                f"{episodes[0].id!r}"
            )

    future = FutureControls(future)
    if future is FutureControls.PLANNED:
        for ep in episodes:
            if ep.planned is None:
                raise DataError(f"make_windows: episode {ep.id!r} has no planned controls; "
                                "windows of planned controls need a closed-loop log")
            if ep.planned.shape[1] < horizon:
                raise DataError(f"make_windows: episode {ep.id!r} holds plans of "
                                f"{ep.planned.shape[1]} samples, shorter than the horizon "
                                f"{horizon}")
    hist_off = np.arange(-history, 0)
    hor_off = np.arange(horizon)
    starts = [np.arange(history, len(ep) - horizon + 1, stride) for ep in episodes]
    n = sum(s.size for s in starts)
    if n == 0:
        longest = max(len(ep) for ep in episodes)
        raise DataError(
            f"make_windows: no episode is long enough for one window of history {history} + "
            f"horizon {horizon} = {history + horizon} samples (longest episode: {longest}); "
            "use a shorter history/horizon or longer episodes"
        )
    # filled in place, episode by episode: the windows repeat every sample history + horizon
    # over stride times, so lists of per-episode blocks and a concatenation would hold them
    # twice at the peak
    first = episodes[0]

    def empty(like: np.ndarray, length: int) -> np.ndarray:
        return np.empty((n, length, *like.shape[1:]), dtype=like.dtype)

    hx, hu = empty(first.states, history), empty(first.controls, history)
    u, x = empty(first.controls, horizon), empty(first.states, horizon)
    ext = {k: empty(first.extras[k], horizon) for k in extra_names}
    hext = {k: empty(first.extras[k], history) for k in extra_names}
    episode, start = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    row = 0
    for e, (ep, st) in enumerate(zip(episodes, starts, strict=True)):
        if st.size == 0:
            continue
        rows = slice(row, row + st.size)
        hi = st[:, None] + hist_off[None, :]  # [n, T_o]
        fi = st[:, None] + hor_off[None, :]  # [n, H]
        hx[rows], hu[rows] = ep.states[hi], ep.controls[hi]
        u[rows] = (ep.controls[fi] if future is FutureControls.APPLIED
                   else ep.planned[st, :horizon])
        x[rows] = ep.states[fi]
        episode[rows], start[rows] = e, st
        for k in extra_names:
            ext[k][rows], hext[k][rows] = ep.extras[k][fi], ep.extras[k][hi]
        row += st.size
    return Windows(history_states=hx, history_controls=hu, controls=u, states=x, extras=ext,
                   episode=episode, start=start, history_extras=hext)


def concat_windows(parts: Sequence[Windows]) -> Windows:
    """Windows of several :func:`make_windows` calls as one batch, in order; each part's
    ``episode`` indices follow the previous parts' (as if cut from one episode list).

    Raises:
        DataError: no parts, or parts of other windows or channels.
    """
    parts = [p for p in parts if len(p)] or list(parts[:1])
    if not parts:
        raise DataError("concat_windows: no windows given")
    first = parts[0]
    for p in parts[1:]:
        if (p.history, p.horizon) != (first.history, first.horizon) or \
                set(p.extras) != set(first.extras) or \
                p.states.shape[2] != first.states.shape[2] or \
                p.controls.shape[2] != first.controls.shape[2]:
            raise DataError("concat_windows: the parts have other windows or channels")
    offsets = np.cumsum([0] + [int(p.episode.max()) + 1 for p in parts[:-1]])

    def cat(get):
        return np.concatenate([get(p) for p in parts])

    return Windows(history_states=cat(lambda p: p.history_states),
                   history_controls=cat(lambda p: p.history_controls),
                   controls=cat(lambda p: p.controls), states=cat(lambda p: p.states),
                   extras={k: cat(lambda p, k=k: p.extras[k]) for k in first.extras},
                   episode=np.concatenate([p.episode + o for p, o in zip(parts, offsets,
                                                                          strict=True)]),
                   start=cat(lambda p: p.start),
                   history_extras={k: cat(lambda p, k=k: p.history_extras[k])
                                   for k in first.history_extras})
