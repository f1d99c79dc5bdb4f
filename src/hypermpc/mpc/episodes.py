"""One closed-loop episode's record and the statistics of many (the ``mpc`` entry of
``results.json``, schema in the README)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Score", "EpisodeResult", "summarise", "episode_record"]


@dataclass(frozen=True)
class Score:
    """How one episode went: ``cost`` (lower is better), ``success``, more ``metrics``."""

    cost: float
    success: bool
    metrics: dict[str, float] = field(default_factory=dict)


@dataclass(kw_only=True)
class EpisodeResult:
    """One closed-loop episode.

    Attributes:
        x0: the initial condition.
        states: ``[T + 1, nx]`` MPC states (row ``t`` before step ``t``).
        applied: ``[T, nu]`` controls applied over each period.
        hidden: the plant's hidden signals, each ``[T + 1]`` (row ``t`` before step ``t``).
        theta: ``[T, P]`` θ of the first MPC interval at each step.
        score: the task's judgement.
        failed_steps: steps whose solve failed (the shifted previous plan was applied, or
            over the QP budget the QP's iterate).
        solve_ms, inference_ms: ``[T]`` per-step times.
        statuses: failure messages and how often each occurred.
        inexact_steps: steps that took an unconverged but KKT-checked QP step.
        retried_steps: steps whose QP was solved a second time with the retry settings.
        over_budget_steps: steps whose QP stopped at the solver's ``qp_budget``.
        theta_out_of_range_steps: steps whose θ left a parameter's declared range
            (:attr:`~hypermpc.mpc.controller.StepInfo.theta_out_of_range`).
        period_ms: the control period, ms (a step over it — inference and solve — would
            miss its deadline on a real system).
        plans: with ``keep_plans``, every step's :class:`~hypermpc.mpc.solver.Plan` (the
            prediction the applied control came from); otherwise None.
        stage_theta: with ``keep_plans``, ``[T, N, P]`` the stage-wise θ of every step.
        predictor_states: with ``keep_data``, ``[S + 1, nx]`` the predictor model's states
            as its history recorded them, one per sample it was fed (``S = T`` unless the
            plant reports samples inside a period, :meth:`Plant.samples`); otherwise None.
        predictor_controls: with ``keep_data``, ``[S, nu]`` the controls the history
            recorded with them.
        sample_hidden: with ``keep_data``, the plant's hidden signals at those samples
            (each ``[S]``; a sample inside a period has the period's start values unless
            the plant reports its own, :meth:`Plant.sample_hidden`).
        planned: with ``keep_data``, ``[S, H, nu]`` the planned controls the predictor was
            given at each control step (on its sample grid), for a sample inside a period
            shifted by the samples since the step; otherwise None.
    """

    x0: np.ndarray
    states: np.ndarray
    applied: np.ndarray
    hidden: dict[str, np.ndarray]
    theta: np.ndarray
    score: Score
    failed_steps: int
    solve_ms: np.ndarray
    inference_ms: np.ndarray
    statuses: dict = field(default_factory=dict)
    inexact_steps: int = 0
    retried_steps: int = 0
    over_budget_steps: int = 0
    theta_out_of_range_steps: int = 0
    period_ms: float = float("nan")
    plans: list | None = None
    stage_theta: np.ndarray | None = None
    predictor_states: np.ndarray | None = None
    predictor_controls: np.ndarray | None = None
    sample_hidden: dict | None = None
    planned: np.ndarray | None = None

    @property
    def over_period_steps(self) -> int:
        """Steps whose inference and solve together took longer than the control period."""
        return int(np.sum(self.solve_ms + self.inference_ms > self.period_ms))

    @property
    def cost(self) -> float:
        return self.score.cost

    @property
    def success(self) -> bool:
        return self.score.success


def episode_record(episode: EpisodeResult) -> dict:
    """One episode's outcome as written to results.json / control.json."""
    return {"x0": episode.x0.tolist(), "cost": episode.cost, "success": bool(episode.success),
            **episode.score.metrics, "final_state": episode.states[-1].tolist(),
            "failed_steps": episode.failed_steps}


def summarise(episodes: list[EpisodeResult]) -> dict:
    """The ``mpc`` entry of results.json (schema in the README) for one controller."""
    costs = np.array([e.cost for e in episodes])
    solve = np.concatenate([e.solve_ms for e in episodes])
    inference = np.concatenate([e.inference_ms for e in episodes])
    steps = max(sum(len(e.solve_ms) for e in episodes), 1)
    success = np.array([e.success for e in episodes])
    summary = {
        "cost_mean": float(costs.mean()), "cost_std": float(costs.std()),
        "cost_mean_success": float(costs[success].mean()) if success.any() else None,
        "success_rate": float(success.mean()),
        "solver_failure_rate": float(np.mean([e.failed_steps > 0 for e in episodes])),
        "failed_step_fraction": float(sum(e.failed_steps for e in episodes) / steps),
        "inexact_qp_step_fraction": float(sum(e.inexact_steps for e in episodes) / steps),
        "qp_retry_step_fraction": float(sum(e.retried_steps for e in episodes) / steps),
        "over_budget_step_fraction": float(sum(e.over_budget_steps for e in episodes) / steps),
        "over_period_step_fraction": float(sum(e.over_period_steps for e in episodes) / steps),
        "theta_out_of_range_step_fraction": float(
            sum(e.theta_out_of_range_steps for e in episodes) / steps),
        "step_ms_p95": float(np.percentile(solve + inference, 95)),
        "solve_ms_median": float(np.median(solve)),
        "solve_ms_p95": float(np.percentile(solve, 95)),
        "inference_ms_median": float(np.median(inference)),
        "n_episodes": len(episodes),
    }
    summary["metrics"] = list(episodes[0].score.metrics)
    for key in episodes[0].score.metrics:
        values = np.array([e.score.metrics[key] for e in episodes], dtype=float)
        summary[f"{key}_median"] = float(np.median(values))
        finite = values[np.isfinite(values)]  # e.g. a lap time of an episode without a lap
        summary[f"{key}_mean"] = float(finite.mean()) if finite.size else float("nan")
    return summary
