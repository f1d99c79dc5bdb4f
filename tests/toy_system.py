"""A toy system that runs the whole engine in seconds: a cart whose load comes and goes.

The model is a point mass with linear drag, ``ṗ = v, v̇ = (F − b v) / m``; the plant's mass
switches between an empty and a loaded value every ``LOAD_PERIOD_S`` seconds, which the
model cannot see (the hidden cause HyperPM anticipates, as the pendulum's backlash). The
data are random piecewise-constant pushes simulated with NumPy; the closed-loop task holds
the cart at a position reference with a 10-node MPC. ``tests/e2e/test_engine.py`` runs
``reproduce`` on it; the README's "Adding a system" shows this declaration.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hypermpc.data import DatasetSchema, Episode, save_dataset
from hypermpc.experiment import (
    Anticipation,
    Check,
    ClosedLoop,
    DataSource,
    Oracle,
    System,
    anticipation_section,
    tiny_preset,
)
from hypermpc.experiment.defaults import default_system
from hypermpc.models import DynamicsModel, Parameter, Variable
from hypermpc.mpc import OCP
from hypermpc.mpc.closed_loop import HeldOracle, Plant, Score, Task, TaskSettings
from hypermpc.mpc.options import RTIOptions

DT = 0.05
"""Sample time and control period, s."""
EMPTY, LOADED = 1.0, 2.0
"""The plant's mass without and with its load, kg."""
LOAD_PERIOD_S = 1.0
DRAG = 0.5


def _cart(ops, x, u, theta):
    mass, drag = theta[0], theta[1]
    return ops.stack([x[1], (u[0] - drag * x[1]) / mass])


CART = DynamicsModel(
    name="toy_cart", states=(Variable("p", "m"), Variable("v", "m/s")),
    controls=(Variable("force", "N"),),
    parameters=(Parameter("m", "kg", 1.5, positive=True), Parameter("b", "N s/m", 0.5,
                                                                     positive=True)),
    dynamics=_cart, description="A point mass with linear drag.")


def _mass(t: np.ndarray, phase: float) -> np.ndarray:
    loaded = (np.floor(t / LOAD_PERIOD_S + phase) % 2) == 1
    return np.where(loaded, LOADED, EMPTY)


def _simulate(x0, forces, phase, t0=0.0, substeps=10):
    """Explicit Euler with ``substeps`` per sample; returns states ``[T + 1, 2]``."""
    x = np.asarray(x0, dtype=float).copy()
    out = [x.copy()]
    h = DT / substeps
    for k, force in enumerate(forces):
        for j in range(substeps):
            m = float(_mass(np.array(t0 + k * DT + j * h), phase))
            x = x + h * np.array([x[1], (force - DRAG * x[1]) / m])
        out.append(x.copy())
    return np.array(out)


def generate_toy_data(out_dir: str | Path, n_episodes: int = 12, seed: int = 0) -> Path:
    """Episodes of 6 s: pushes held for 0.25 s, the load phase drawn per episode."""
    rng = np.random.default_rng(seed)
    n = int(6.0 / DT)
    episodes = []
    for k in range(n_episodes):
        forces = np.repeat(rng.uniform(-2, 2, n // 5 + 1), 5)[:n]
        phase = float(rng.uniform(0, 2))
        states = _simulate(rng.normal(0, 0.2, 2), forces[:-1], phase)
        t = np.arange(n) * DT
        episodes.append(Episode(id=f"episode_{k}", t=t, states=states,
                                controls=forces[:, None], extras={"mass": _mass(t, phase)}))
    schema = DatasetSchema(model="toy_cart", sample_time=DT, states={"p": "p", "v": "v"},
                           controls={"force": "force"}, extras={"mass": "mass"},
                           units={"p": "m", "v": "m/s", "force": "N", "mass": "kg"})
    return save_dataset(out_dir, episodes, schema)


class CartPlant(Plant):
    def __init__(self):
        self.t, self.x, self.phase = 0.0, np.zeros(2), 0.0

    def reset(self, initial):
        self.t, self.x, self.phase = 0.0, np.asarray(initial[:2], float), float(initial[2])
        return self.x.copy()

    def step(self, control):
        self.x = _simulate(self.x, [float(control[0])], self.phase, self.t)[-1]
        self.t += DT
        return self.x.copy()

    def hidden(self):
        return {"mass": float(_mass(np.array(self.t), self.phase))}


@dataclass(frozen=True)
class HoldConfig(TaskSettings):
    n_nodes: int = 10
    dt: float = DT
    episode_s: float = 1.0
    n_episodes: int = 2
    seed: int = 0
    target: float = 1.0


class Hold(Task):
    """Move the cart to ``target`` and hold it there; |F| ≤ 3 N."""

    model = CART

    def make_plant(self):
        return CartPlant()

    def ocp(self, model):
        q = np.diag([10.0, 1.0])
        return OCP(model, self.settings.n_nodes, DT,
                   stage_cost=lambda x, u, r: (x - r).T @ q @ (x - r) + 0.01 * u.T @ u,
                   terminal_cost=lambda x, r: 10 * (x - r).T @ q @ (x - r),
                   u_lower=[-3.0], u_upper=[3.0], stage_parameters=True)

    def solver_options(self):
        return RTIOptions()

    def initial_conditions(self):
        rng = np.random.default_rng(self.settings.seed)
        return np.stack([rng.normal(0, 0.1, self.settings.n_episodes),
                         np.zeros(self.settings.n_episodes),
                         rng.uniform(0, 2, self.settings.n_episodes)], axis=-1)

    def mpc_state(self, observation, last_control):
        return np.asarray(observation[:2], float)

    def reference(self, step):
        return np.array([self.settings.target, 0.0])

    def score(self, states, applied):
        error = states[:, 0] - self.settings.target
        return Score(float(DT * np.sum(error**2)), bool(abs(error[-1]) < 0.5),
                     {"final_error": float(abs(error[-1]))})

    def oracle(self, name, theta_const, plant):
        def theta(th, hidden):
            th[0] = hidden["mass"]
            return th

        return HeldOracle(theta_const, self.settings.n_nodes, plant, theta)


TINY = tiny_preset(default_system(CART).preset("quick"), n_episodes=12, history=5, horizon=10,
                   stride_train=2, stride_val=5, stride_test=5)
"""The paper's seven predictors with the default system's networks, cut down for tests."""


def _true_mass(windows, dt):
    """``[W, H, P]`` the plant's mass over each window's horizon (NaN for the drag)."""
    theta = np.full(windows.states.shape[:2] + (CART.n_params,), np.nan)
    theta[..., 0] = windows.extras["mass"]
    return theta


TOY = System(
    name="toy", title="A cart whose load comes and goes", model=CART, state_weights=(1.0, 1.0),
    presets={"tiny": TINY}, proposed="hyperpm", data=DataSource(generate=generate_toy_data),
    checks=(Check("hyperpm", "<", 10.0, "const_l"),),
    tasks=(ClosedLoop(name="hold", title="Hold a position", task=Hold,
                      settings={"tiny": HoldConfig()},
                      controllers=("const_l", "hyperpm", "oracle"),
                      oracles=(Oracle("oracle", "const_l"),)),),
    sections=(anticipation_section(Anticipation(_true_mass, (("mass", ("m",)),))),),
    description="A point mass whose load switches every second; NumPy simulation.")
