"""The pendulum swing-up (Table 1, MPC columns) as a task on the generic closed loop: MPC
state ``[q, dq, τ_prev]``, control dτ/dt; the plan's τ from node 1 on is applied and is
HyperPM's planned controls (``x[1:, 2]``). Choices: ``docs/pendulum.md``."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hypermpc.errors import ConfigError
from hypermpc.models import PENDULUM, PENDULUM_MPC
from hypermpc.mpc import OCP, graded_intervals
from hypermpc.mpc.closed_loop import HeldOracle, Score, Task, TaskSettings
from hypermpc.mpc.options import SolverOptions, options_for
from hypermpc.systems.pendulum.sim import PendulumPlant

__all__ = ["SwingUpConfig", "SwingUp", "X_REF", "stage_costs"]

X_REF = np.array([np.pi, 0.0, 0.0])


@dataclass(frozen=True)
class SwingUpConfig(TaskSettings):
    """The swing-up and its MPC (Sec. 4.2 and appendix B.4; the authors' code where they are
    silent; every field in ``docs/pendulum.md``):
    ``soft_torque`` None is the paper's hard torque bound, ``backlash_deg`` None a plant
    without backlash, ``terminal_scale`` 10 the paper's (the reference code's: 350).
    ``coarse_nodes`` None: the horizon is ``n_nodes`` intervals of ``dt``; M: the same
    horizon ``n_nodes·dt`` on M intervals, ``fine_nodes`` of ``dt`` and then growing
    (:func:`~hypermpc.mpc.graded_intervals`). ``qp_cond_n``: the QP's partial condensing
    (``"auto"``: ⌈N/8⌉ stages, as acados; None: none)."""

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
    coarse_nodes: int | None = None
    fine_nodes: int = 20
    qp_budget: int | None = None
    qp_cond_n: int | str | None = "auto"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.coarse_nodes is not None:
            if self.fine_nodes >= self.coarse_nodes:
                raise ConfigError(f"--fine-nodes {self.fine_nodes} must be less than "
                                  f"--coarse-nodes {self.coarse_nodes}: the graded grid starts "
                                  "with --fine-nodes intervals of dt and grows over the rest")
            if self.coarse_nodes > self.n_nodes:
                raise ConfigError(f"--coarse-nodes {self.coarse_nodes} must not exceed --nodes "
                                  f"{self.n_nodes}: it puts the same horizon on fewer intervals")

    @property
    def intervals(self) -> np.ndarray | float:
        """The MPC's ``dt``: one step, or the graded grid's interval lengths."""
        if self.coarse_nodes is None:
            return self.dt
        return graded_intervals(self.dt, self.n_nodes * self.dt, self.coarse_nodes,
                                min(self.fine_nodes, self.coarse_nodes))


def _stage_cost(config: SwingUpConfig, x, u, r):
    """ℓ = eᵀQe + uᵀRu with the angle error wrapped (CasADi); the one definition of it."""
    e = x - r
    e = ca.vertcat(ca.atan2(ca.sin(e[0]), ca.cos(e[0])), e[1:])
    return ca.bilin(np.diag(config.q), e, e) + config.r * ca.sumsqr(u)


@functools.lru_cache(maxsize=8)
def _stage_cost_function(config: SwingUpConfig) -> ca.Function:
    xs, us = ca.SX.sym("x", 3), ca.SX.sym("u", 1)
    return ca.Function("ell", [xs, us], [_stage_cost(config, xs, us, ca.DM(X_REF))])


def stage_costs(x: np.ndarray, u: np.ndarray, config: SwingUpConfig) -> np.ndarray:
    """``ℓ(x_t, u_t)`` for ``x [T, 3]``, ``u [T]`` (wrapped angle error, no dt weight)."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    u = np.asarray(u, dtype=float).reshape(1, -1)
    return np.asarray(_stage_cost_function(config).map(x.shape[0])(x.T, u)).ravel()


def _oracle_theta(theta: np.ndarray, hidden: dict) -> np.ndarray:
    """The no-backlash model's θ, gr = 0 while the gears are apart (the oracle of Sec. 4.2)."""
    if hidden.get("contact", 1.0) < 0.5:
        theta[PENDULUM.parameter_index("gr")] = 0.0
    return theta


class SwingUp(Task):
    """Swing the pendulum from near hanging to upright and hold it there."""

    model = PENDULUM

    def make_plant(self) -> PendulumPlant:
        return PendulumPlant(self.settings.backlash_deg)

    def ocp(self, model=None) -> OCP:
        """The swing-up OCP on the torque-as-state model (whatever the predictor's model)."""
        c = self.settings
        soft = {} if c.soft_torque is None else dict(  # |τ| soft from node 2 on
            soft_states=(2,), soft_l1=c.soft_torque[0], soft_l2=c.soft_torque[1],
            soft_from_node=2)
        intervals = c.intervals
        return OCP(PENDULUM_MPC, c.n_nodes if c.coarse_nodes is None else c.coarse_nodes,
                   intervals, stage_cost=lambda x, u, r: _stage_cost(c, x, u, r),
                   cost_per_second=c.integral_cost,
                   terminal_cost=lambda x, r: c.terminal_scale * _stage_cost(
                       c, x, ca.DM.zeros(1), r),
                   x_lower=[-np.inf, -np.inf, -c.tau_max], x_upper=[np.inf, np.inf, c.tau_max],
                   u_lower=-c.dtau_max, u_upper=c.dtau_max, stage_parameters=True, **soft)

    def solver_options(self) -> SolverOptions:
        c = self.settings
        if c.method == "ipopt":
            return options_for("ipopt")
        options = {"qp_accept_tol": c.qp_accept_tol, "qp_budget": c.qp_budget,
                   "qp_cond_n": c.qp_cond_n}
        if c.method == "rti":
            options["max_iter"] = c.rti_iterations
        return options_for(c.method, **options)

    def initial_conditions(self) -> np.ndarray:
        """``[episodes, 2]``: q0 ~ U(−π/2, π/2), dq0 ~ U(−0.5, 0.5), seeded."""
        rng = np.random.default_rng(self.settings.seed)
        q0 = rng.uniform(-np.pi / 2, np.pi / 2, self.settings.n_episodes)
        dq0 = rng.uniform(-0.5, 0.5, self.settings.n_episodes)
        return np.stack([q0, dq0], axis=-1)

    def reference(self, step: int) -> np.ndarray:
        return X_REF

    def mpc_state(self, observation, last_control) -> np.ndarray:
        return np.array([observation[0], observation[1], last_control[0]])

    def plan_controls(self, plan) -> np.ndarray:
        return plan.x[1:, 2:3]

    def applied_control(self, plan) -> np.ndarray:
        tau_max = self.settings.tau_max
        return np.array([float(np.clip(plan.x[1, 2], -tau_max, tau_max))])

    def score(self, states, applied) -> Score:
        """Cost Σ dt·ℓ over the recorded states; success when the final ℓ is small."""
        c = self.settings
        rates = np.diff(np.concatenate([[0.0], applied[:, 0]])) / c.dt
        costs = stage_costs(states[:-1], rates, c)
        final = float(stage_costs(states[-1:], [0.0], c)[0])
        return Score(float(c.dt * costs.sum()), final < c.success_threshold,
                     {"final_cost": final})

    def oracle(self, name, theta_const, plant) -> HeldOracle:
        c = self.settings
        return HeldOracle(theta_const, c.n_nodes if c.coarse_nodes is None else c.coarse_nodes,
                          plant, _oracle_theta)

    def describe_initial(self, initial) -> str:
        return f"q0 = {initial[0]:.2f} rad, dq0 = {initial[1]:.2f} rad/s"
