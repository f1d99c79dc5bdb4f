"""The closed loop: a plant, a task, HyperMPC, episodes and their statistics — written once.

A :class:`Plant` is a simulator: it resets to an initial condition, steps one control
period under a control, and exposes what an oracle may read (:meth:`Plant.hidden`). A
:class:`Task` is the control problem on it: its OCP and solver options, the reference,
the MPC state built from an observation, the state the predictor's history records, the
controls a plan applies, the score of an episode (cost, success, metrics), its initial
conditions and, optionally, an oracle's parameters. :func:`run_episode` runs HyperMPC
(Algorithm 1) on them; :func:`run_controller` runs every episode of one trained run;
:func:`summarise` gives the ``mpc`` entry of ``results.json`` (schema in the README).
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hypermpc.models import DynamicsModel
from hypermpc.mpc.closed_loop_data import SampleLog
from hypermpc.mpc.controller import HyperMPC, ParameterSource, PredictorParameters
from hypermpc.mpc.episodes import EpisodeResult, Score, episode_record, summarise
from hypermpc.mpc.ocp import OCP
from hypermpc.mpc.options import SolverOptions
from hypermpc.mpc.solver import Plan, build_solver
from hypermpc.mpc.status import Status

__all__ = ["Plant", "Task", "TaskSettings", "Score", "HeldOracle", "EpisodeResult", "run_episode",
           "make_controller", "run_controller", "summarise", "episode_record"]


class Plant(abc.ABC):
    """A simulated system under control, stepped once per control period."""

    @abc.abstractmethod
    def reset(self, initial: np.ndarray) -> np.ndarray:
        """Start from an initial condition (one row of :meth:`Task.initial_conditions`);
        returns the first observation."""

    @abc.abstractmethod
    def step(self, control: np.ndarray) -> np.ndarray:
        """Hold ``control`` over one control period; returns the next observation."""

    def hidden(self) -> dict[str, float]:
        """What the plant's model cannot see but an oracle may read (e.g. gear contact)."""
        return {}

    def samples(self) -> list[np.ndarray]:
        """The observations at the predictor's sample times inside the last period, after
        its start and before its end (a control period of several training samples: the
        history is fed at the rate the predictor was trained at); default none."""
        return []

    def sample_hidden(self) -> list[dict[str, float]] | None:
        """The hidden signals at :meth:`samples` (None, default: a logged dataset gives
        those samples the hidden signals of the period's start)."""
        return None


@dataclass(frozen=True, kw_only=True)
class TaskSettings:
    """What the settings of every closed-loop task have; a task's own settings derive from
    it, add their fields and redefine the defaults they need::

        @dataclass(frozen=True)
        class HoldConfig(TaskSettings):
            n_nodes: int = 10
            target: float = 1.0

    Attributes:
        n_nodes: the MPC's shooting intervals.
        dt: the control period, s (and the MPC's interval unless the task grades its grid).
        episode_s: the episode's length, s.
        n_episodes: episodes per controller (``hypermpc control --episodes``).
        seed: of the initial conditions (``hypermpc control --seed``).
    """

    n_nodes: int = 100
    dt: float = 0.01
    episode_s: float = 10.0
    n_episodes: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        from hypermpc.errors import ConfigError

        name = type(self).__name__
        if not (isinstance(self.n_nodes, int) and self.n_nodes >= 1):
            raise ConfigError(f"{name}: n_nodes must be a number of intervals >= 1, got "
                              f"{self.n_nodes!r}")
        if not (self.dt > 0 and self.episode_s > 0):
            raise ConfigError(f"{name}: dt and episode_s must be > 0 s, got dt {self.dt!r}, "
                              f"episode_s {self.episode_s!r}")
        if not (isinstance(self.n_episodes, int) and self.n_episodes >= 1):
            raise ConfigError(f"{name}: n_episodes must be >= 1, got {self.n_episodes!r}")

    @property
    def n_steps(self) -> int:
        """Control steps per episode."""
        return int(round(self.episode_s / self.dt))


class Task(abc.ABC):
    """A closed-loop task: what the MPC solves and how an episode is judged.

    Args:
        settings: the task's frozen :class:`TaskSettings` (stored in results as a dict);
            ``hypermpc control --episodes/--seed`` set its ``n_episodes`` and ``seed``.
        data: for a task whose episodes come from logs (a tracking task's references), the
            test split's episodes (:class:`~hypermpc.data.Dataset`); None otherwise.
    """

    model: DynamicsModel
    """The predictor's model: runs of this model can control the task."""

    def __init__(self, settings: TaskSettings, data=None):
        if not isinstance(settings, TaskSettings):
            raise TypeError(f"{type(self).__name__}: settings must be a TaskSettings "
                            f"dataclass (derive the task's settings from "
                            f"hypermpc.mpc.closed_loop.TaskSettings), got "
                            f"{type(settings).__name__}")
        self.settings = settings
        self.data = data

    # --- what the experiment needs to set up ----------------------------------------------
    @property
    def n_steps(self) -> int:
        """Control steps per episode."""
        return self.settings.n_steps

    @property
    def period(self) -> float:
        """The control period, s (the plant steps this long under each control)."""
        return self.settings.dt

    @abc.abstractmethod
    def make_plant(self) -> Plant:
        """A fresh plant (one per controller; reset before every episode)."""

    @abc.abstractmethod
    def ocp(self, model: DynamicsModel) -> OCP:
        """The OCP with stage-wise parameters for a predictor of ``model`` (the task's
        model or a variant of it, e.g. with a residual network)."""

    @abc.abstractmethod
    def solver_options(self) -> SolverOptions:
        """The solver's settings (:mod:`hypermpc.mpc.options`: ``RTIOptions()`` for the
        real-time iteration with the defaults)."""

    @abc.abstractmethod
    def initial_conditions(self) -> np.ndarray:
        """``[episodes, ...]`` the seeded initial conditions, the same for every controller."""

    @abc.abstractmethod
    def reference(self, step: int) -> np.ndarray:
        """The OCP's reference at control step ``step`` (``[nx]`` or ``[N + 1, nx]``)."""

    @abc.abstractmethod
    def score(self, states: np.ndarray, applied: np.ndarray) -> Score:
        """Judge an episode from its MPC states ``[T + 1, nx]`` and controls ``[T, nu]``."""

    # --- how observations and plans map to the MPC and the predictor (defaults: identity) -
    def begin_episode(self, initial: np.ndarray) -> np.ndarray:
        """Prepare an episode (e.g. its reference); returns what the plant resets to."""
        return initial

    def initial_control(self) -> np.ndarray:
        """The control taken as applied before the first step (and in the history)."""
        return np.zeros(self.model.nu)

    def mpc_state(self, observation: np.ndarray, last_control: np.ndarray) -> np.ndarray:
        """The OCP's initial state from an observation and the last applied control."""
        return np.asarray(observation, dtype=float)

    def predictor_state(self, observation: np.ndarray) -> np.ndarray:
        """The predictor model's state, as its history records it."""
        return np.asarray(observation, dtype=float)

    def predictor_control(self, observation: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """The predictor model's control at an observation, as its history records it
        (default: the control applied; a model whose controls are measured actuator
        states, such as the car's wheel speed and steering angle, reads them here)."""
        return np.asarray(applied, dtype=float)

    @property
    def delay(self) -> float:
        """How long after the measurement the OCP's node 0 lies, s: a task that compensates
        an actuation delay predicts the state that far ahead in :meth:`mpc_state`
        (default 0)."""
        return 0.0

    def initial_guess(self, x0: np.ndarray) -> Plan | None:
        """The solver's guess at an episode's first step (default None: the solver's cold
        start, every node at ``x0``)."""
        return None

    def ocp_parameters(self, theta: np.ndarray, x0: np.ndarray, plan: Plan | None
                       ) -> np.ndarray:
        """The OCP's stage parameters from the predictor's ``θ [N, P]``, the initial state
        and the previous plan (None on an episode's first step); default ``θ`` (an OCP
        whose model has parameters the predictor does not give, e.g. a track's curvature,
        appends them here)."""
        return theta

    def plan_controls(self, plan: Plan) -> np.ndarray:
        """``[N, nu]`` the predictor-model controls the plan applies from each node."""
        return plan.u

    def applied_control(self, plan: Plan) -> np.ndarray:
        """The control applied to the plant over the next period."""
        return np.asarray(plan.u[0], dtype=float)

    def oracle(self, name: str, theta_const: np.ndarray, plant: Plant) -> ParameterSource:
        """The parameter source of oracle ``name`` (reads ``plant.hidden()``)."""
        raise ValueError(f"this task has no oracle {name!r}")

    def describe_initial(self, initial: np.ndarray) -> str:
        """A short label of an initial condition for figures."""
        return ""


class HeldOracle:
    """An oracle's parameter source: θ from what the plant hides now, held over the horizon.

    Args:
        theta: ``[P]`` the base parameters (a trained run's θ_const).
        n_nodes: the MPC's ``N``.
        plant: the plant whose :meth:`Plant.hidden` state is read at every step.
        adjust: ``(θ copy, hidden) -> θ`` the parameters given what the plant hides.
    """

    def __init__(self, theta, n_nodes: int, plant: Plant, adjust):
        self.theta, self.n_nodes = np.asarray(theta, dtype=float), n_nodes
        self.plant, self.adjust = plant, adjust

    @property
    def theta_const(self) -> np.ndarray:
        return self.theta

    def __call__(self, history_states, history_controls, planned) -> np.ndarray:
        theta = self.adjust(self.theta.copy(), self.plant.hidden())
        return np.tile(theta, (self.n_nodes, 1))


def run_episode(controller: HyperMPC, plant: Plant, task: Task, initial, *,
                keep_plans: bool = False, keep_data: bool = False) -> EpisodeResult:
    """One episode from ``initial``: observe, predict θ, solve, apply, every period.

    ``keep_plans`` also records every step's plan and stage-wise θ (to see what the
    controller expected at each step; ``N·(nx + nu + P)`` numbers a step); ``keep_data``
    what a dataset of the episode needs
    (:func:`hypermpc.mpc.closed_loop_data.dataset_episodes`): the predictor's states
    and the planned controls it was given (``H·nu`` numbers a step)."""
    initial = np.asarray(initial, dtype=float)
    obs = plant.reset(task.begin_episode(initial))
    last = task.initial_control()
    controller.reset(task.predictor_state(obs), task.predictor_control(obs, last))
    T = task.n_steps
    states, hidden, thetas, plans, stage_theta = [], [], [], [], []
    log = SampleLog() if keep_data else None
    applied = np.zeros((T, last.shape[0]))
    solve_ms, inference_ms = np.zeros(T), np.zeros(T)
    failed, inexact, retried, over_budget, outside, statuses = 0, 0, 0, 0, 0, {}
    for t in range(T):
        x = task.mpc_state(obs, last)
        states.append(x)
        hidden.append(plant.hidden())
        plan, info = controller.step(x, task.reference(t))
        control = task.applied_control(plan)
        applied[t] = control
        thetas.append(info.theta[0])
        if keep_plans:
            plans.append(plan)
            stage_theta.append(np.array(info.theta, dtype=float))
        solve_ms[t], inference_ms[t] = info.solve_s * 1e3, info.inference_s * 1e3
        inexact += info.status.inexact_qp > 0
        retried += info.status.qp_retries > 0
        over_budget += info.status.status is Status.OVER_BUDGET
        outside += info.theta_out_of_range
        if not info.status.success:
            failed += 1
            statuses[info.status.message] = statuses.get(info.status.message, 0) + 1
        samples = [np.array(obs, dtype=float)]  # a plant may reuse its observation array
        obs = plant.step(control)
        samples += plant.samples()
        inside = plant.sample_hidden() if keep_data else None
        for j, sample in enumerate(samples):
            state, u = task.predictor_state(sample), task.predictor_control(sample, control)
            controller.observe(state, u)
            if log is not None:
                log.add(state, u, hidden[-1] if j == 0 or inside is None else inside[j - 1],
                        info.planned, offset=j)
        last = control
    states.append(task.mpc_state(obs, last))
    hidden.append(plant.hidden())
    states = np.asarray(states)
    signals = {k: np.array([h[k] for h in hidden], dtype=float) for k in hidden[0]}
    data = log.fields(task.predictor_state(obs)) if log is not None else {}
    return EpisodeResult(x0=initial, states=states, applied=applied, hidden=signals,
                         theta=np.asarray(thetas), score=task.score(states, applied),
                         failed_steps=failed, solve_ms=solve_ms, inference_ms=inference_ms,
                         statuses=statuses, inexact_steps=inexact, retried_steps=retried,
                         over_budget_steps=over_budget, theta_out_of_range_steps=outside,
                         period_ms=task.period * 1e3, plans=plans if keep_plans else None,
                         stage_theta=np.asarray(stage_theta) if keep_plans else None, **data)


def make_controller(task: Task, run_dir: str | Path, plant: Plant, oracle: str | None = None
                    ) -> HyperMPC:
    """HyperMPC for a trained run (or an oracle built on the run's θ_const).

    Raises:
        hypermpc.training.checkpoint.CheckpointError: not a usable run directory, or a run
            of another model than the task controls.
    """
    from hypermpc.training.checkpoint import CheckpointError, load_run

    predictor, config = load_run(run_dir)
    if config.model != task.model.name:
        raise CheckpointError(f"{run_dir}: a run of the {config.model!r} model cannot control "
                         f"this task, whose predictor model is {task.model.name!r}; train one "
                         f"on that system's data")
    solver = build_solver(task.ocp(predictor.model), options=task.solver_options())
    ocp = solver.ocp
    if oracle is not None:
        parameters = task.oracle(oracle, np.asarray(predictor.theta_const, dtype=float), plant)
    else:
        parameters = PredictorParameters(predictor, n_nodes=ocp.n_nodes, dt=ocp.intervals,
                                         sample_time=config.sample_time,
                                         horizon=config.horizon, delay=task.delay)
    controller = HyperMPC(solver, parameters, history_length=config.history,
                          planned_length=config.horizon, sample_time=config.sample_time,
                          nu=task.model.nu, plan_controls=task.plan_controls,
                          delay=task.delay, stage_data=task.ocp_parameters,
                          initial_guess=task.initial_guess)
    # compile the predictor once before the first control step (not inside the loop's timing)
    model = task.model
    parameters(np.zeros((config.history, model.nx)), np.zeros((config.history, model.nu)),
               np.zeros((config.horizon, model.nu)))
    return controller


def run_controller(task: Task, run_dir: str | Path, *, oracle: str | None = None,
                   initial: np.ndarray | None = None, name: str = "", log=None,
                   keep_data: bool = False) -> dict:
    """Every episode of one controller from the task's initial conditions (``keep_data``:
    with what
    :func:`hypermpc.mpc.closed_loop_data.dataset_episodes` needs).

    Returns:
        ``{"summary": summarise(...) + seconds and solver builds, "episodes":
        [EpisodeResult], "theta_const": [P]}``.
    """
    plant = task.make_plant()
    t0 = time.perf_counter()
    controller = make_controller(task, run_dir, plant, oracle)
    initial = task.initial_conditions() if initial is None else np.asarray(initial, float)
    episodes = []
    for k, x0 in enumerate(initial):
        episode = run_episode(controller, plant, task, x0, keep_data=keep_data)
        episodes.append(episode)
        if log is not None:
            log(f"  [{name or oracle or Path(run_dir).name}] episode {k + 1}/{len(initial)}: "
                f"cost {episode.cost:.2f}, {'success' if episode.success else 'no success'}, "
                f"{episode.failed_steps} failed solves")
    summary = summarise(episodes)
    summary["seconds"] = time.perf_counter() - t0
    summary["solver_builds"] = controller.solver.n_builds
    return {"summary": summary, "episodes": episodes,
            "theta_const": np.asarray(controller.parameters.theta_const)}


