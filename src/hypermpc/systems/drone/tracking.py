"""Trajectory tracking with the rope-suspended payload (the paper's drone MPC, appendix C.4)
as a task on the generic closed loop.

The references are the test split's recorded positions (attitude upright, velocities 0);
each episode starts where its reference starts, hovering with the payload at rest. The MPC
is the predictor's model itself (nominal or with the residual network), thrusts 0–13 N, the
stage costs weighted by dt (as acados integrates them) plus the terminal cost. The episode
cost is the reference's: Σ over steps from ``cost_from_s`` on of the post-step state's and
the applied thrusts' weighted squared errors (``q_eval``, ``r_eval``). Choices and their
evidence: ``docs/drone.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hypermpc.models.quadrotor import GRAVITY, PAYLOAD_MASS, QUADROTOR, VEHICLE_MASS
from hypermpc.mpc import OCP
from hypermpc.mpc.closed_loop import HeldOracle, Score, Task, TaskSettings
from hypermpc.mpc.options import SolverOptions, options_for
from hypermpc.systems.drone.sim import DronePlant

__all__ = ["TrackingConfig", "Tracking"]

_UPRIGHT = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class TrackingConfig(TaskSettings):
    """The tracking task and its MPC (appendix C.4, the authors' code where it is silent; every
    field in ``docs/drone.md``):
    ``n_episodes`` test episodes in split order (``seed`` is not used: the references are
    the data), ``q``/``r`` the MPC's weights, ``q_eval``/``r_eval`` the episode cost's,
    ``success_rmse`` the position RMSE (m) below which an episode counts as tracked."""

    n_nodes: int = 160
    dt: float = 0.01
    episode_s: float = 18.0
    n_episodes: int = 3
    seed: int = 0
    q: tuple[float, ...] = (100, 100, 100, 10, 10, 10, 10, 1e-3, 1e-3, 1e-3, 1, 1, 1)
    r: float = 0.01
    q_eval: tuple[float, ...] = (100, 100, 100, 10, 10, 10, 10, 1e-3, 1e-3, 1e-3, 0.1, 0.1,
                                 0.1)
    r_eval: float = 0.001
    u_max: float = 13.0
    cost_from_s: float = 3.0
    success_rmse: float = 0.5
    rope_length: float = 1.0
    rope: str = "tendon"
    plant_timestep: float = 1e-4
    method: str = "rti"


class Tracking(Task):
    """Follow a recorded flight's positions with the payload swinging below."""

    model = QUADROTOR

    def __init__(self, settings: TrackingConfig, data=None):
        super().__init__(settings, data)
        if data is None:
            raise ValueError("the tracking task needs the test episodes to follow (data)")
        self._positions = [ep.states[:, :3] for ep in data]
        self._starts = [ep.states[0] for ep in data]
        self._reference = self._positions[0]

    def _hover(self, mass: float) -> float:
        return mass * GRAVITY / 4

    def make_plant(self) -> DronePlant:
        c = self.settings
        return DronePlant(c.rope_length, c.rope, timestep=c.plant_timestep, sample_time=c.dt)

    def ocp(self, model) -> OCP:
        c = self.settings
        q = np.diag(c.q)
        hover = self._hover(float(model.nominal[0]))

        def stage(x, u, r):
            return c.dt * (ca.bilin(q, x - r, x - r) + c.r * ca.sumsqr(u - hover))

        return OCP(model, c.n_nodes, c.dt, stage_cost=stage,
                   terminal_cost=lambda x, r: ca.bilin(q, x - r, x - r),
                   u_lower=[0.0] * 4, u_upper=[c.u_max] * 4, stage_parameters=True)

    def solver_options(self) -> SolverOptions:
        return options_for(self.settings.method)

    def initial_conditions(self) -> np.ndarray:
        """``[episodes, 1]``: indices of the test episodes to follow."""
        n = min(self.settings.n_episodes, len(self._positions))
        return np.arange(n, dtype=float)[:, None]

    def begin_episode(self, initial) -> np.ndarray:
        k = int(initial[0])
        self._reference = self._positions[k]
        start = np.array(self._starts[k], dtype=float)
        start[3:7], start[7:] = _UPRIGHT, 0.0  # hovering at the reference's first point
        return start

    def _positions_from(self, step: int, count: int) -> np.ndarray:
        index = np.minimum(np.arange(step, step + count), len(self._reference) - 1)
        return self._reference[index]

    def reference(self, step: int) -> np.ndarray:
        x_ref = np.zeros((self.settings.n_nodes + 1, 13))
        x_ref[:, :3] = self._positions_from(step, self.settings.n_nodes + 1)
        x_ref[:, 3:7] = _UPRIGHT
        return x_ref

    def initial_control(self) -> np.ndarray:
        return np.full(4, self._hover(VEHICLE_MASS + PAYLOAD_MASS))

    def applied_control(self, plan) -> np.ndarray:
        return np.clip(np.asarray(plan.u[0], dtype=float), 0.0, self.settings.u_max)

    def score(self, states, applied) -> Score:
        """The reference's episode cost from ``cost_from_s`` on; success by position RMSE."""
        c = self.settings
        start = int(round(c.cost_from_s / c.dt))
        steps = np.arange(start, len(applied))
        target = np.zeros((len(steps), 13))
        target[:, :3] = self._positions_from(start + 1, len(steps))
        target[:, 3:7] = _UPRIGHT
        error = states[steps + 1] - target
        hover = self._hover(VEHICLE_MASS + PAYLOAD_MASS)
        cost = float(np.sum(error ** 2 @ np.asarray(c.q_eval))
                     + c.r_eval * np.sum((applied[steps] - hover) ** 2))
        distance = np.linalg.norm(error[:, :3], axis=1)
        rmse = float(np.sqrt(np.mean(distance ** 2)))
        finite = bool(np.isfinite(cost))
        return Score(cost if finite else float("inf"), finite and rmse < c.success_rmse,
                     {"position_rmse": rmse, "position_error_max": float(distance.max())})

    def oracle(self, name, theta_const, plant) -> HeldOracle:
        """The vehicle's own mass and the rope force the simulator measures now, held over
        the horizon (``oracle``: on ``const_l``'s θ, ``oracle_res``: on the residual's)."""
        names = QUADROTOR.parameter_names
        mass, forces = names.index("m"), [names.index(f) for f in ("fx", "fy", "fz")]

        def adjust(theta, hidden):
            theta[mass] = VEHICLE_MASS
            theta[forces] = [hidden["rope_fx"], hidden["rope_fy"], hidden["rope_fz"]]
            return theta

        return HeldOracle(theta_const, self.settings.n_nodes, plant, adjust)

    def describe_initial(self, initial) -> str:
        return f"test episode {int(initial[0])}"
