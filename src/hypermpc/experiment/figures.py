"""Figures every system gets: test-window rollouts, predicted θ, closed-loop trajectories.

A system declares which test windows its prediction figures show and which θ they draw
(:class:`~hypermpc.experiment.system.PredictionFigures`); :func:`prediction_figures`
draws them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hypermpc.evaluation.figures import plot_parameter_trajectories, plot_rollouts
from hypermpc.evaluation.mpc_figures import plot_closed_loop, plot_closed_loop_parameters
from hypermpc.experiment.system import ClosedLoop, PredictionFigures

__all__ = ["pick_windows", "prediction_figures", "rollout_figure", "parameter_figure",
           "closed_loop_figures"]


def pick_windows(score: np.ndarray, episodes: np.ndarray, count: int) -> list[int]:
    """The ``count`` windows with the lowest ``score``, at most one per episode, best first.

    Systems choose the test windows they plot by a rule on the data (never on a model's
    error) expressed as this score.
    """
    chosen, used = [], set()
    for index in np.argsort(score, kind="stable"):
        if episodes[index] not in used:
            chosen.append(int(index))
            used.add(episodes[index])
        if len(chosen) == count:
            break
    return chosen


def prediction_figures(ctx, spec: PredictionFigures) -> list[Path]:
    """The rollout figure and the θ figures of ``spec`` on the windows it chooses."""
    windows = next(iter(ctx.evaluations.values()))["windows"]
    chosen = list(spec.choose(ctx, windows))
    labels = [spec.label(ctx, windows, i) if spec.label is not None else
              f"test window {i} (episode {windows.episode[i]}, start {windows.start[i]})"
              for i in chosen]
    paths = [rollout_figure(ctx, chosen, labels, spec.margin, spec.states, spec.relative)]
    for figure in spec.parameters:
        signal = None if figure.signal is None else figure.signal(ctx, windows)[chosen]
        needed = None if figure.needed is None else figure.needed(ctx, windows)[chosen]
        for name in (n for n in figure.predictors if n in ctx.evaluations):
            named = {k: v.format(name=name) for k, v in
                     (("title", figure.title), ("label", figure.label)) if v is not None}
            paths.append(parameter_figure(
                ctx, name, figure.filename.format(name=name), chosen, labels, signal,
                figure.signal_label, **({} if needed is None else {"needed": needed}),
                **named, **figure.options))
    return paths


def rollout_figure(ctx, chosen: list[int], labels: list[str], margin: float,
                   states: tuple[int, ...] | None = None,
                   relative: tuple[int, ...] = ()) -> Path:
    """Every table model's rollout on the chosen test windows, beside the truth.

    Angles and the ``relative`` states (e.g. positions that drift over tens of metres) are
    drawn relative to the window's first sample (a spinning pendulum reaches tens of
    radians); each state's y range is the truth's ± 50 % ± ``margin``, so a diverging
    baseline does not hide the others. ``states``: the rows shown (default all).
    """
    results = {n: ctx.evaluations[n] for n in ctx.system.table if n in ctx.evaluations}
    windows = next(iter(results.values()))["windows"]
    model = ctx.system.model
    angle = np.array([v.angle or i in relative for i, v in enumerate(model.states)],
                     dtype=float)
    offset = windows.states[chosen][:, :1, :] * angle
    truth = windows.states[chosen] - offset
    predictions = {n: r["predicted"][chosen] - offset for n, r in results.items()}
    span = [(truth[..., s].min(), truth[..., s].max()) for s in range(truth.shape[2])]
    ylims = [(lo - 0.5 * (hi - lo) - margin, hi + 0.5 * (hi - lo) + margin) for lo, hi in span]
    names = [f"{v.name} − {v.name}(0) [{v.unit}]" if angle[i] else f"{v.name} [{v.unit}]"
             for i, v in enumerate(model.states)]
    shown = list(range(model.nx)) if states is None else list(states)
    t = np.arange(windows.horizon) * ctx.dataset.schema.sample_time
    return plot_rollouts(ctx.fig_dir / "prediction_rollouts.png", t, truth[..., shown],
                         {n: p[..., shown] for n, p in predictions.items()},
                         [names[i] for i in shown], labels, [ylims[i] for i in shown])


def parameter_figure(ctx, name: str, filename: str, chosen: list[int], labels: list[str],
                     signal: np.ndarray | None, signal_label: str, **options) -> Path:
    """Predictor ``name``'s θ over the chosen test windows above a signal of the data (None:
    none; ``options``: those of
    :func:`~hypermpc.evaluation.figures.plot_parameter_trajectories`). A predictor with
    one θ per window (HyperDynamics) is drawn constant over the horizon.
    """
    result = ctx.evaluations[name]
    horizon = result["windows"].horizon
    t = np.arange(horizon) * ctx.dataset.schema.sample_time
    theta = result["theta_half"][chosen]
    theta = np.repeat(theta, horizon, axis=1) if theta.shape[1] == 1 else theta[:, ::2]
    return plot_parameter_trajectories(
        ctx.fig_dir / filename, t, theta, ctx.system.model.parameter_names, signal,
        signal_label, np.asarray(result["predictor"].theta_const), labels, **options)


def closed_loop_figures(fig_dir: Path, decl: ClosedLoop, task, results: dict) -> list[Path]:
    """Trajectories of every controller from the same initial conditions, and the θ one
    predictor gave the MPC during its first successful episode."""
    spec = decl.figure
    names = list(results)
    episodes = {n: results[n]["episodes"][:spec.n_show] for n in names}
    first = episodes[names[0]]
    t = np.arange(first[0].states.shape[0]) * task.period
    labels = []
    for k, episode in enumerate(first):
        detail = task.describe_initial(episode.x0)
        labels.append(f"episode {k}" + (f" ({detail})" if detail else ""))
    trajectories = {n: [_relative(task, e) if spec.relative_to_reference else e.states
                        for e in episodes[n]] for n in names}
    paths = [plot_closed_loop(fig_dir / f"mpc_{decl.name}.png", t, trajectories,
                              spec.channels, labels, target=spec.target,
                              target_period=spec.target_period)]
    if spec.parameters_of in results:
        result = results[spec.parameters_of]
        k = next((i for i, e in enumerate(result["episodes"]) if e.success), 0)
        episode = result["episodes"][k]
        shade = None if spec.shade is None else episode.hidden[spec.shade][:-1]
        paths.append(plot_closed_loop_parameters(
            fig_dir / f"mpc_{spec.parameters_of}_parameters.png", t[:-1], episode.theta,
            result["theta_const"], task.model.parameter_names, shade=shade,
            shade_label=spec.shade_label,
            states=(_relative(task, episode) if spec.relative_to_reference
                    else episode.states)[:-1, [spec.channels[0][0]]],
            state_label=spec.channels[0][1], rows=spec.parameter_rows,
            needed=None if spec.needed is None else spec.needed(episode, task.period),
            needed_label=spec.needed_label,
            title=f"{spec.parameters_of}'s θ for the first MPC interval during episode {k}"))
    return paths


def _relative(task, episode) -> np.ndarray:
    """``episode.states`` minus the task's reference at each step (the first node's)."""
    task.begin_episode(episode.x0)
    reference = np.stack([task.reference(k)[0] for k in range(episode.states.shape[0])])
    return episode.states - reference
