"""The pendulum swing-up with HyperMPC (the paper's Table 1, MPC columns; reference §3.6–3.7).

MPC: state ``[q, dq, τ]``, control ``dτ/dt`` (:data:`~hypermpc.models.PENDULUM_MPC`), the
same parameters θ = [m, l, b, f, gr] as the trained predictors, RK4 multiple shooting with
``n_nodes`` intervals of ``dt``, |τ| ≤ τ_max, stage cost ``e_xᵀQe_x + uᵀRu`` and terminal
cost ``terminal_scale·e_xᵀQe_x`` with ``e_x = x − x_ref`` and its angle wrapped to
[−π, π] (``atan2(sin e, cos e)``, whose derivative is 1, so the Gauss–Newton Hessian stays
the constant ``2Q``). Target ``x_ref = [π, 0, 0]``. The torque bound is soft from node 2 on
(``soft_torque``; node 1, the torque applied next, and the terminal node stay hard), and a
QP that HPIPM's fast mode leaves unconverged is retried in its robust mode: with the paper's
hard bound at every node the real-time QPs fail in most episodes of every controller
(docs/decisions.md).

Plant: the MuJoCo pendulum with backlash (:class:`~hypermpc.systems.pendulum.sim.
PendulumSimulator`), torque held over each 0.01 s sample. At step ``i`` the MPC state is
``[q_i, dq_i, τ_{i−1}]`` (the torque applied over the last sample); the torque applied over
the next sample is the plan's ``τ`` at node 1 (``τ_{i−1} + dτ_0·dt``, as in the reference),
so the torque column ``plan.x[1:, 2]`` is what the plan applies from each node — the
planned controls fed to HyperPM (shifted by one step, Algorithm 1).

Oracle adaptation (reference §3.6): the constant model trained on data *without* backlash,
with its gear ratio set to 0 while the simulator reports the gears out of contact, held over
the horizon.

Metrics (reference §3.7): episode cost ``Σ_t dt·ℓ(x_t, u_t)`` over the recorded states
``t = 0 … T−1`` (the state before each step, wrapped angle error); success when the stage
cost of the final state is below 0.01; an episode counts as a solver failure when any step's
solve failed (the loop then applies the shifted previous plan and continues).
"""

from __future__ import annotations

import concurrent.futures
import functools
import multiprocessing
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from hypermpc.models import PENDULUM_MPC
from hypermpc.mpc import OCP, build_solver
from hypermpc.mpc.controller import HyperMPC, PredictorParameters

__all__ = ["SwingUpConfig", "swingup_ocp", "soft_torque_options", "initial_states",
           "stage_costs", "run_episode", "episode_record",
           "make_controller", "run_controller", "run_swingup", "summarise", "OracleParameters",
           "CONTROLLERS", "QUICK_SWINGUP", "PAPER_SWINGUP", "TINY_SWINGUP", "SWINGUP_PRESETS",
           "ORACLE_EPISODES"]

CONTROLLERS = ("const_s", "const_l", "hd_s", "hd_l", "hyperpm", "hyperpm_eac", "oracle")
"""Controllers of the paper's MPC table (``res`` has no MPC column there)."""

X_REF = np.array([np.pi, 0.0, 0.0])


@dataclass(frozen=True)
class SwingUpConfig:
    """The swing-up task and its MPC.

    Attributes:
        n_nodes: MPC shooting intervals (reference: 350, a 3.5 s horizon).
        dt: MPC interval, s (= the plant's sample time here).
        episode_s: episode length, s.
        n_episodes: episodes per controller.
        seed: seed of the initial states (the same for every controller).
        q: state weights of ``[q, dq, τ]``.
        r: control weight.
        terminal_scale: terminal weight = ``terminal_scale·Q``: 10 as in the paper and the
            issue; the reference code used 350 (``Qe_scaler·N``, not weighted by dt), with
            which every controller of the quick runs swings up, ``const_s`` included (see
            docs/decisions.md).
        tau_max: torque bound, N m.
        dtau_max: torque-rate bound, N m/s.
        success_threshold: success when the final stage cost is below this.
        backlash_deg: the plant's free play on each side (None: no backlash).
        method: solver method (``"rti"`` real time, ``"sqp"``, ``"ipopt"``).
        rti_iterations: Gauss–Newton SQP iterations per control step of ``"rti"``.
        integral_cost: weigh the stage costs by ``dt`` in the OCP (``Σ dt·ℓ_k + ℓ_N``, the
            discretised ``∫ℓ dt + ℓ_f``, as acados does in the reference); False: ``Σ ℓ_k +
            ℓ_N``.
        soft_torque: ``(L1, L2)`` weights of a soft torque bound from node 2 on (node 1, the
            torque applied next, and the terminal node stay hard; OCP ``soft_states``), or
            None for the hard bound at every node (the paper's formulation). With the hard
            bound, a plan saturated over a long stretch leaves the linearised upright
            unstable and uncontrollable, the QP's exact solution explodes late in the
            horizon and HPIPM stops at its iteration limit (docs/decisions.md).
        qp_accept_tol: take a QP step HPIPM did not declare converged when its relative KKT
            residual, checked by us, is at most this (0: never; see
            :func:`hypermpc.mpc.build_solver`).
    """

    n_nodes: int = 350
    dt: float = 0.01
    episode_s: float = 10.0
    n_episodes: int = 20
    seed: int = 42
    q: tuple[float, float, float] = (1.0, 0.1, 0.001)
    r: float = 1e-8
    terminal_scale: float = 10.0
    tau_max: float = 1.0
    dtau_max: float = np.inf
    success_threshold: float = 0.01
    backlash_deg: float | None = 15.0
    method: str = "rti"
    integral_cost: bool = True
    rti_iterations: int = 1
    soft_torque: tuple[float, float] | None = (100.0, 100.0)
    qp_accept_tol: float = 1e-6

    @property
    def n_steps(self) -> int:
        return int(round(self.episode_s / self.dt))


PAPER_SWINGUP = SwingUpConfig()
QUICK_SWINGUP = SwingUpConfig()
"""The swing-up is the same for quick and paper (20 episodes, 350 nodes, 10 s)."""
TINY_SWINGUP = SwingUpConfig(n_nodes=30, episode_s=0.3, n_episodes=2)
"""For tests."""
SWINGUP_PRESETS = {"quick": QUICK_SWINGUP, "paper": PAPER_SWINGUP, "tiny": TINY_SWINGUP}
ORACLE_EPISODES = {"quick": 100, "paper": 360, "tiny": 12}
"""Episodes of no-backlash data the oracle's constant model is trained on, per preset."""


def _stage_cost(config: SwingUpConfig, x, u, r):
    """ℓ = eᵀQe + uᵀRu with the angle error wrapped (CasADi); the one definition of the cost."""
    e = x - r
    e = ca.vertcat(ca.atan2(ca.sin(e[0]), ca.cos(e[0])), e[1:])
    return ca.bilin(np.diag(config.q), e, e) + config.r * ca.sumsqr(u)


def swingup_ocp(config: SwingUpConfig) -> OCP:
    """The swing-up OCP (stage-wise θ, wrapped angle error)."""
    weight = config.dt if config.integral_cost else 1.0
    zero = ca.DM.zeros(1)

    def stage(x, u, r):
        return weight * _stage_cost(config, x, u, r)

    def terminal(x, r):
        return config.terminal_scale * _stage_cost(config, x, zero, r)

    tau = config.tau_max
    return OCP(PENDULUM_MPC, config.n_nodes, config.dt, stage_cost=stage, terminal_cost=terminal,
               x_lower=[-np.inf, -np.inf, -tau], x_upper=[np.inf, np.inf, tau],
               u_lower=-config.dtau_max, u_upper=config.dtau_max, stage_parameters=True,
               **soft_torque_options(config.soft_torque))


def soft_torque_options(weights: tuple[float, float] | None) -> dict:
    """OCP options of the soft torque bound from node 2 on (``{}`` for None: hard bound)."""
    if weights is None:
        return {}
    return {"soft_states": (2,), "soft_l1": weights[0], "soft_l2": weights[1],
            "soft_from_node": 2}


@functools.lru_cache(maxsize=8)
def _stage_cost_function(config: SwingUpConfig) -> ca.Function:
    xs, us = ca.SX.sym("x", 3), ca.SX.sym("u", 1)
    return ca.Function("ell", [xs, us], [_stage_cost(config, xs, us, ca.DM(X_REF))])


def stage_costs(x: np.ndarray, u: np.ndarray, config: SwingUpConfig) -> np.ndarray:
    """``ℓ(x_t, u_t)`` for ``x [T, 3]``, ``u [T]`` (wrapped angle error, no dt weight)."""
    ell = _stage_cost_function(config)
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    u = np.asarray(u, dtype=float).reshape(1, -1)
    return np.asarray(ell.map(x.shape[0])(x.T, u)).ravel()


def initial_states(config: SwingUpConfig) -> np.ndarray:
    """``[n_episodes, 2]`` seeded ``q0 ~ U(−π/2, π/2)``, ``dq0 ~ U(−0.5, 0.5)``."""
    rng = np.random.default_rng(config.seed)
    q0 = rng.uniform(-np.pi / 2, np.pi / 2, config.n_episodes)
    dq0 = rng.uniform(-0.5, 0.5, config.n_episodes)
    return np.stack([q0, dq0], axis=-1)


class OracleParameters:
    """The oracle's parameters: θ of a no-backlash model, gr = 0 while the gears are apart.

    Reads the simulator's hidden contact state at every call and holds the result over the
    horizon (reference §3.6).
    """

    def __init__(self, theta: np.ndarray, n_nodes: int, simulator=None):
        from hypermpc.models import PENDULUM

        self.theta = np.asarray(theta, dtype=float)
        self.n_nodes = n_nodes
        self.gr_index = PENDULUM.parameter_index("gr")
        self.simulator = simulator

    @property
    def theta_const(self) -> np.ndarray:
        """The no-backlash model's θ (gears in contact)."""
        return self.theta

    def __call__(self, history_states, history_controls, planned) -> np.ndarray:
        theta = self.theta.copy()
        if self.simulator is not None and not self.simulator.in_contact:
            theta[self.gr_index] = 0.0
        return np.tile(theta, (self.n_nodes, 1))


@dataclass
class EpisodeResult:
    """One closed-loop episode.

    Attributes:
        x0: ``[2]`` initial ``[q, dq]``.
        states: ``[T + 1, 3]`` MPC states ``[q, dq, τ_prev]`` (row ``t`` before step ``t``).
        applied: ``[T]`` torque applied over each sample.
        contact: ``[T + 1]`` gears in contact (plant's hidden state).
        theta: ``[T, P]`` θ of the first MPC interval at each step.
        costs: ``[T]`` stage cost of each recorded state.
        cost: ``Σ dt·costs``.
        final_cost: stage cost of the final state.
        success: ``final_cost < success_threshold``.
        failed_steps: steps whose solve failed.
        solve_ms, inference_ms: ``[T]`` per-step times.
        statuses: failure messages and how often each occurred.
        inexact_steps: steps that took an unconverged but KKT-checked QP step
            (:attr:`~hypermpc.mpc.solver.SolveStatus.inexact_qp`).
        retried_steps: steps whose QP was solved a second time with the retry settings
            (:attr:`~hypermpc.mpc.solver.SolveStatus.qp_retries`).
    """

    x0: np.ndarray
    states: np.ndarray
    applied: np.ndarray
    contact: np.ndarray
    theta: np.ndarray
    costs: np.ndarray
    cost: float
    final_cost: float
    success: bool
    failed_steps: int
    solve_ms: np.ndarray
    inference_ms: np.ndarray
    statuses: dict = field(default_factory=dict)
    inexact_steps: int = 0
    retried_steps: int = 0


def run_episode(controller: HyperMPC, simulator, x0, config: SwingUpConfig) -> EpisodeResult:
    """One swing-up episode from ``x0 = [q0, dq0]`` (τ0 = 0)."""
    obs = simulator.reset(float(x0[0]), float(x0[1]))
    controller.reset(obs)
    tau_prev = 0.0
    T = config.n_steps
    states, applied, contact = [], np.zeros(T), []
    thetas, solve_ms, inference_ms = [], np.zeros(T), np.zeros(T)
    failed, inexact, retried, statuses = 0, 0, 0, {}
    for t in range(T):
        x = np.array([obs[0], obs[1], tau_prev])
        states.append(x)
        contact.append(simulator.in_contact)
        plan, info = controller.step(x, X_REF)
        tau = float(np.clip(plan.x[1, 2], -config.tau_max, config.tau_max))
        applied[t] = tau
        thetas.append(info.theta[0])
        solve_ms[t], inference_ms[t] = info.solve_s * 1e3, info.inference_s * 1e3
        inexact += info.status.inexact_qp > 0
        retried += info.status.qp_retries > 0
        if not info.status.success:
            failed += 1
            key = info.status.message
            statuses[key] = statuses.get(key, 0) + 1
        controller.observe(obs, [tau])
        obs = simulator.step(tau)
        tau_prev = tau
    states.append(np.array([obs[0], obs[1], tau_prev]))
    contact.append(simulator.in_contact)
    states = np.asarray(states)
    rates = np.diff(np.concatenate([[0.0], applied])) / config.dt
    costs = stage_costs(states[:-1], rates, config)
    final = float(stage_costs(states[-1:], [0.0], config)[0])
    return EpisodeResult(np.asarray(x0, float), states, applied, np.asarray(contact),
                         np.asarray(thetas), costs, float(config.dt * costs.sum()), final,
                         final < config.success_threshold, failed, solve_ms, inference_ms,
                         statuses, inexact, retried)


def make_controller(name: str, run_dir: str | Path, config: SwingUpConfig, simulator
                    ) -> HyperMPC:
    """The HyperMPC loop for a trained run (``oracle``: a no-backlash constant run)."""
    from hypermpc.training.checkpoint import load_run

    predictor, run_config = load_run(run_dir)
    if run_config["model"] != "pendulum":
        raise ValueError(f"{run_dir}: a {run_config['model']!r} run cannot control the "
                         "pendulum; train one with `hypermpc train pendulum`")
    options = {} if config.method == "ipopt" else {"qp_accept_tol": config.qp_accept_tol}
    if config.method == "rti":
        options["max_iter"] = config.rti_iterations
    solver = build_solver(swingup_ocp(config), config.method, **options)
    horizon, sample_time = run_config["horizon"], run_config["sample_time"]
    if name == "oracle":
        parameters = OracleParameters(np.asarray(predictor.theta_const), config.n_nodes,
                                      simulator)
    else:
        parameters = PredictorParameters(predictor, n_nodes=config.n_nodes, dt=config.dt,
                                         sample_time=sample_time, horizon=horizon)
    controller = HyperMPC(solver, parameters, history_length=run_config["history"],
                          planned_length=horizon, sample_time=sample_time, nu=1,
                          plan_controls=_torque_plan)
    # compile the predictor once before the first control step (not inside the loop's timing)
    parameters(np.zeros((run_config["history"], 2)), np.zeros((run_config["history"], 1)),
               np.zeros((horizon, 1)))
    return controller


def _torque_plan(plan):
    """The torque the plan applies from each node: τ at the next node (``x[1:, 2]``)."""
    return plan.x[1:, 2:3]


def run_controller(name: str, run_dir: str | Path, config: SwingUpConfig,
                   x0s: np.ndarray | None = None, log=None) -> dict:
    """All episodes of one controller; returns ``{"summary": ..., "episodes": [...]}``."""
    from hypermpc.systems.pendulum.sim import PendulumSimulator

    simulator = PendulumSimulator(config.backlash_deg)
    t0 = time.perf_counter()
    controller = make_controller(name, run_dir, config, simulator)
    x0s = initial_states(config) if x0s is None else np.asarray(x0s, dtype=float)
    episodes = []
    for k, x0 in enumerate(x0s):
        ep = run_episode(controller, simulator, x0, config)
        episodes.append(ep)
        if log is not None:
            log(f"  [{name}] episode {k + 1}/{len(x0s)}: cost {ep.cost:.2f}, "
                f"{'success' if ep.success else 'no success'}, {ep.failed_steps} failed solves")
    summary = summarise(episodes)
    summary["seconds"] = time.perf_counter() - t0
    summary["solver_builds"] = controller.solver.n_builds
    return {"summary": summary, "episodes": episodes,
            "theta_const": np.asarray(controller.parameters.theta_const)}


def episode_record(episode: EpisodeResult) -> dict:
    """One episode's outcome as written to results.json / control.json."""
    return {"x0": episode.x0.tolist(), "cost": episode.cost, "success": bool(episode.success),
            "final_cost": episode.final_cost, "final_state": episode.states[-1].tolist(),
            "failed_steps": episode.failed_steps}


def summarise(episodes: list[EpisodeResult]) -> dict:
    """The ``mpc`` entry of results.json (SPEC §7) for one controller."""
    costs = np.array([e.cost for e in episodes])
    solve = np.concatenate([e.solve_ms for e in episodes])
    inference = np.concatenate([e.inference_ms for e in episodes])
    steps = sum(len(e.solve_ms) for e in episodes)
    success = np.array([e.success for e in episodes])
    return {
        "cost_mean": float(costs.mean()), "cost_std": float(costs.std()),
        "cost_mean_success": float(costs[success].mean()) if success.any() else None,
        "success_rate": float(success.mean()),
        "solver_failure_rate": float(np.mean([e.failed_steps > 0 for e in episodes])),
        "failed_step_fraction": float(sum(e.failed_steps for e in episodes) / max(steps, 1)),
        "inexact_qp_step_fraction": float(sum(e.inexact_steps for e in episodes)
                                          / max(steps, 1)),
        "qp_retry_step_fraction": float(sum(e.retried_steps for e in episodes)
                                        / max(steps, 1)),
        "solve_ms_median": float(np.median(solve)),
        "solve_ms_p95": float(np.percentile(solve, 95)),
        "inference_ms_median": float(np.median(inference)),
        "n_episodes": len(episodes),
        "final_cost_median": float(np.median([e.final_cost for e in episodes])),
    }


def _worker(name: str, run_dir: str, config_dict: dict, verbose: bool) -> tuple[str, dict]:
    import sys

    config = SwingUpConfig(**config_dict)

    def log(message):
        print(message, file=sys.stderr, flush=True)

    return name, run_controller(name, run_dir, config, log=log if verbose else None)


def run_swingup(run_dirs: dict[str, str | Path], config: SwingUpConfig, *,
                workers: int = 1, log=print, verbose: bool = False) -> dict[str, dict]:
    """Every controller on the same seeded initial states, ``workers`` in parallel.

    Args:
        run_dirs: ``controller name -> run directory`` (``oracle`` -> a constant model
            trained without backlash).
        config: the task.
        workers: processes (each runs whole controllers).
        log: one-line status printer.
        verbose: also print every episode.

    Returns:
        ``name -> {"summary", "episodes"}`` in the order of ``run_dirs``.
    """
    items = [(n, str(d)) for n, d in run_dirs.items()]
    out: dict[str, dict] = {}
    if workers <= 1 or len(items) == 1:
        for name, run_dir in items:
            out[name] = run_controller(name, run_dir, config, log=log if verbose else None)
            log(_line(name, out[name]["summary"]))
    else:
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(min(workers, len(items)),
                                                    mp_context=context) as pool:
            futures = [pool.submit(_worker, n, d, asdict(config), verbose) for n, d in items]
            for future in concurrent.futures.as_completed(futures):
                name, result = future.result()
                out[name] = result
                log(_line(name, result["summary"]))
    return {n: out[n] for n, _ in items}


def _line(name: str, s: dict) -> str:
    return (f"  {name}: cost {s['cost_mean']:.2f} ± {s['cost_std']:.2f}, success "
            f"{100 * s['success_rate']:.0f} %, solver failures in "
            f"{100 * s['solver_failure_rate']:.0f} % of episodes, solve "
            f"{s['solve_ms_median']:.2f} ms (p95 {s['solve_ms_p95']:.2f}), inference "
            f"{s['inference_ms_median']:.3f} ms ({s['seconds']:.0f} s)")
