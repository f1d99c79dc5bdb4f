"""The race: HyperMPC drives the simulated lab car around a track for a fixed time.

Each episode starts on the centre line of one of the race's tracks, rolling straight at
``start_speed``, and lasts ``episode_s``. The MPC (:mod:`hypermpc.systems.racing.frenet`)
runs every ``dt`` = 30 ms (three of the plant's 10 ms command periods, about the paper's
33 Hz) over N = 80 intervals: the first is the control period and the others share the
rest of the authors' 2.64 s horizon. Real-time iteration with HPIPM, one Gauss–Newton step
per control step.

What the predictor needs is kept at its training rate: the history gets every 10 ms sample
(the plant reports the two samples inside each period), its states are ``[v_x, v_y, r]``
and its controls the *measured* wheel speed and steering angle (the logs' columns); the
planned controls are the plan's ``ω``, ``δ`` states resampled onto the 10 ms grid.

Delay compensation: the plant applies each command 20 ms late, so the MPC plans from the
state predicted 20 ms ahead under the command already on its way (one RK4 step of the
Frenet model at the identified parameters), and the predictor's θ and planned controls are
timed from the measurement accordingly (:attr:`Race.delay`).

The episode's score is the paper's: the total cost ``ℓ = ℓ_p + ℓ_s``, with the progress
``ℓ_p = −(s_T − s_0)`` (metres driven along the centre line) and the safety penalty
``ℓ_s``, the sum over control steps of the soft track bounds, the control smoothness and
the slip terms of the MPC's own cost (:func:`~hypermpc.systems.racing.frenet.safety_terms`).
Metrics: the lap time (mean of the fastest 80 % of the full laps, the first partial lap
not counted), track-limit exits (times the car's body crossed a boundary), and the
progress. An episode succeeds when the car's centre never left the track.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hypermpc.integrate import rk4_step
from hypermpc.models.car import GRAVITY, MASS, SINGLE_TRACK, WHEELBASE
from hypermpc.mpc import OCP
from hypermpc.mpc.closed_loop import HeldOracle, Plant, Score, Task, TaskSettings
from hypermpc.mpc.options import SolverOptions, options_for
from hypermpc.systems.racing import frenet
from hypermpc.systems.racing.data import track_path
from hypermpc.systems.racing.plant import Car, CarConfig
from hypermpc.systems.racing.track import Track, load_track

__all__ = ["RaceConfig", "Race", "RacePlant", "lap_times", "race_description",
           "driving_statistics"]

PREDICTED_PERIODS = 28
"""Control periods over which the plans' predictions are scored (0.84 s, about the
predictors' training horizon)."""
_SCORED = (("n", 1), ("mu", 2), ("v_x", 3), ("v_y", 4), ("r", 5))
"""The states whose prediction along the run is scored (name, column)."""

RACE_TRACKS = ("lab_monza", "track_bounds_accurate_round_pizza")
"""A track the data were driven on and one they were not."""


@dataclass(frozen=True)
class RaceConfig(TaskSettings):
    """The race and its MPC (fields in ``docs/racing.md``).

    Attributes:
        horizon_s: the MPC's horizon, s (the authors' 80 × 0.033 s).
        tracks: lab track names or TUM-format files; the episodes go round them in turn.
        start_speed: the speed at the start, m/s (the authors' 2.0).
        omega_max: the largest wheel-speed command, m/s.
        delta_max: the largest steering command, rad.
        margin: the car's half-width, m: the MPC's bounds lie this far inside the track's
            and a track-limit exit is the centre coming closer than this to a boundary.
        weights: the cost's :class:`~hypermpc.systems.racing.frenet.RaceWeights`.
        hessian_regularisation: added to the QP's Hessian (the progress term has none).
        step_length: the fraction of each Gauss–Newton step taken (full steps oscillate
            and diverge at the grip limit, where the tyres' forces saturate).
        soft_l1, soft_l2: the penalty of the MPC's box on ``n``, per metre and per m²
            beyond it (the box: the narrowest point of the race's tracks less ``margin``;
            the real-time iteration sees a bound as a constraint, not only through the
            curvature of a penalty that is flat where it starts).
    """

    n_nodes: int = 80
    dt: float = 0.03
    episode_s: float = 30.0
    n_episodes: int = 10
    horizon_s: float = 2.64
    tracks: tuple[str, ...] = RACE_TRACKS
    start_speed: float = 2.0
    omega_max: float = 7.0
    delta_max: float = 0.5
    margin: float = 0.1
    weights: frenet.RaceWeights = frenet.RaceWeights()
    hessian_regularisation: float = 1e-6
    step_length: float = 0.5
    soft_l1: float = 100.0
    soft_l2: float = 1e4
    method: str = "rti"

    @property
    def intervals(self) -> np.ndarray:
        """The first interval is the control period, the others share the rest."""
        rest = (self.horizon_s - self.dt) / (self.n_nodes - 1)
        return np.concatenate([[self.dt], np.full(self.n_nodes - 1, rest)])


def race_description(settings: dict) -> str:
    """The report's paragraph on the race (``settings``: the task's settings as stored)."""
    return (f"Each controller drives {settings['n_episodes']} runs of {settings['episode_s']:g} s "
            f"from the same spread starts on {', '.join(settings['tracks'])} in turn. Total "
            "cost ℓ = ℓ_p + ℓ_s: the progress ℓ_p = −(metres driven along the centre line) and "
            "the safety penalty ℓ_s, the sum over control steps of the soft track bounds, the "
            "control smoothness and the slip terms of the MPC's cost, from the measured "
            "states. Success: the car's centre never left the track; a track exit is the "
            "car's body crossing a boundary. `oracle`: `const_l`'s θ with the l_r that puts "
            "the model's front load on the plant's current one, held over the horizon.")


def driving_statistics(states: np.ndarray, period: float, delta_max: float) -> dict:
    """How a run drives, from ``[T, 5]`` samples ``[v_x, v_y, r, ω, δ]`` every ``period``:
    the 95th percentiles of v_x, |v_y| and |dω/dt| (differences over one period) and the
    fraction of samples with the steering within 5 % of ``delta_max``."""
    states = np.asarray(states, float)
    rate = np.abs(np.diff(states[:, 3])) / period
    return {"v_x_p95": float(np.percentile(states[:, 0], 95)),
            "v_y_p95": float(np.percentile(np.abs(states[:, 1]), 95)),
            "omega_rate_p95": float(np.percentile(rate, 95)) if rate.size else float("nan"),
            "steer_at_limit": float(np.mean(np.abs(states[:, 4]) >= 0.95 * delta_max))}


def lap_times(s: np.ndarray, dt: float, length: float) -> np.ndarray:
    """The full laps' times from an unwrapped arc length sampled every ``dt``: the
    crossings of the start line (``s`` a multiple of ``length``), the first partial lap
    not counted."""
    laps = np.floor(np.asarray(s, float) / length)
    crossings = np.flatnonzero(np.diff(laps) > 0) + 1
    return np.diff(crossings) * dt


class RacePlant(Plant):
    """The car on one of the race's tracks; observations are Frenet states
    ``[s (unwrapped), n, μ, v_x, v_y, r, ω, δ]``."""

    def __init__(self, tracks: tuple[Track, ...], period: float, car: CarConfig):
        self.tracks, self.car = tracks, Car(car)
        self._steps = round(period / car.control_dt)
        self.track, self._laps, self._last_s = tracks[0], 0, 0.0
        self._samples, self._hidden = [], []

    def _observe(self) -> np.ndarray:
        st = self.car.state
        s, n, mu = (float(v) for v in self.track.to_frenet(st.x, st.y, st.yaw))
        length = self.track.length
        if s - self._last_s < -0.5 * length:
            self._laps += 1
        elif s - self._last_s > 0.5 * length:
            self._laps -= 1
        self._last_s = s
        return np.array([s + self._laps * length, n, mu, st.v_x, st.v_y, st.r, st.omega,
                         st.delta])

    def reset(self, initial) -> np.ndarray:
        """``initial = [track index, s0, v0]``: on the centre line at ``s0``, straight."""
        self.track = self.tracks[int(initial[0])]
        x, y, yaw = self.track.to_cartesian(float(initial[1]), 0.0)
        self.car.reset(x=float(x), y=float(y), yaw=float(yaw), v_x=float(initial[2]))
        self._laps, self._last_s = 0, float(initial[1])
        return self._observe()

    def step(self, control) -> np.ndarray:
        self._samples, self._hidden = [], []
        for k in range(self._steps):
            self.car.step(float(control[0]), float(control[1]))
            obs = self._observe()
            if k < self._steps - 1:
                self._samples.append(obs)
                self._hidden.append(self.hidden())
        return obs

    def samples(self) -> list[np.ndarray]:
        return list(self._samples)

    def sample_hidden(self) -> list[dict[str, float]]:
        return list(self._hidden)

    def hidden(self) -> dict[str, float]:
        h = self.car.hidden
        return {"fz_front": h.fz_front, "transfer_long": h.transfer_long,
                "transfer_lat": h.transfer_lat, "ay": h.ay}


class Race(Task):
    """Drive as far as possible along the track in the episode's time, inside its bounds."""

    model = SINGLE_TRACK

    def __init__(self, settings: RaceConfig, data=None):
        super().__init__(settings, data)
        self.tracks = tuple(load_track(track_path(t)) for t in settings.tracks)
        self.car = CarConfig()
        self.lags = frenet.actuator_lags(self.car)
        self.track = self.tracks[0]
        self._x0, self._observed, self._predicted = np.zeros(8), [], []
        self._predict = self._delay_step()

    # --- the OCP ---------------------------------------------------------------------------
    def _model(self, inner=SINGLE_TRACK):
        return frenet.frenet_model(inner, *self.lags)

    def _delay_step(self) -> ca.Function:
        """One RK4 step of the delay on the identified model (θ nominal, κ given)."""
        model = self._model()
        x, u, kappa = ca.SX.sym("x", 8), ca.SX.sym("u", 2), ca.SX.sym("kappa")
        theta = ca.vertcat(ca.DM(SINGLE_TRACK.nominal), kappa)
        return ca.Function("race_delay", [x, u, kappa], [
            rk4_step(model.f_casadi, x, u, theta, theta, theta, self.car.delay_s)])

    def ocp(self, model) -> OCP:
        c, w = self.settings, self.settings.weights
        box = min(min(t.width_left.min(), t.width_right.min()) for t in self.tracks) - c.margin
        return OCP(self._model(model), c.n_nodes, c.intervals,
                   x_lower=[-np.inf, -box] + [-np.inf] * 6,
                   x_upper=[np.inf, box] + [np.inf] * 6, soft_states=(1,),
                   soft_l1=c.soft_l1, soft_l2=c.soft_l2,
                   stage_cost=lambda x, u, r: frenet.stage_cost(x, u, r, w),
                   terminal_cost=lambda x, r: frenet.terminal_cost(x, r, w),
                   stage_residual=lambda x, u, r: frenet.sideslip_residual(x, u, r, w),
                   u_lower=[0.5, -c.delta_max], u_upper=[c.omega_max, c.delta_max])

    def solver_options(self) -> SolverOptions:
        c = self.settings
        if c.method == "ipopt":
            return options_for("ipopt")
        return options_for(c.method, hessian_regularisation=c.hessian_regularisation,
                           step_length=c.step_length)

    def make_plant(self) -> RacePlant:
        return RacePlant(self.tracks, self.settings.dt, self.car)

    # --- the episodes ------------------------------------------------------------------------
    def initial_conditions(self) -> np.ndarray:
        """``[episodes, 3]``: ``[track index, s0, v0]``, the tracks in turn, the starts
        spread round each track from a seeded offset."""
        c = self.settings
        rng = np.random.default_rng(c.seed)
        rows = []
        for k in range(c.n_episodes):
            i = k % len(self.tracks)
            lap = k // len(self.tracks)
            per_track = -(-c.n_episodes // len(self.tracks))
            fraction = (rng.uniform() + lap) / per_track
            rows.append([i, fraction * self.tracks[i].length, c.start_speed])
        return np.asarray(rows)

    def begin_episode(self, initial) -> np.ndarray:
        self.track, self._observed, self._predicted = self.tracks[int(initial[0])], [], []
        return initial

    def initial_control(self) -> np.ndarray:
        return np.array([self.settings.start_speed, 0.0])

    def _bounds(self, s) -> np.ndarray:
        left, right = self.track.widths_at(s)
        m = self.settings.margin
        return np.stack([left - m, right - m], axis=-1)

    def mpc_state(self, observation, last_control) -> np.ndarray:
        """The state 20 ms ahead (delay compensation) under the command on its way."""
        self._observed.append(np.asarray(observation, dtype=float))
        kappa = float(self.track.curvature_at(observation[0]))
        x0 = np.asarray(self._predict(observation, last_control, kappa)).ravel()
        self._x0 = x0
        return x0

    @property
    def delay(self) -> float:
        return self.car.delay_s

    def reference(self, step: int) -> np.ndarray:
        """The bounds at every node, at the arc length the current speed reaches there."""
        times = np.concatenate([[0.0], np.cumsum(self.settings.intervals)])
        s = self._x0[0] + max(self._x0[3], 0.5) * times
        x_ref = np.zeros((len(times), 8))
        x_ref[:, 1:3] = self._bounds(s)
        return x_ref

    def initial_guess(self, x0):
        """The first step's guess: along the centre line at the current speed."""
        from hypermpc.mpc.solver import Plan

        times = np.concatenate([[0.0], np.cumsum(self.settings.intervals)])
        x = np.tile(np.asarray(x0, float), (len(times), 1))
        x[:, 0] = x0[0] + max(x0[3], 0.5) * times
        x[1:, 1:3] = 0.0
        u = np.tile([max(x0[3], 0.5), 0.0], (len(times) - 1, 1))
        return Plan(x, u)

    def ocp_parameters(self, theta, x0, plan) -> np.ndarray:
        """θ with the curvature at each interval's midpoint along the previous plan."""
        c = self.settings
        h = c.intervals
        times = np.concatenate([[0.0], np.cumsum(h)])
        mid = times[:-1] + 0.5 * h
        if plan is None:
            s = x0[0] + max(x0[3], 0.5) * mid
        else:
            # the previous plan one period later, extrapolated at its last speed
            along = np.interp(mid + h[0], times, plan.x[:, 0])
            beyond = mid + h[0] - times[-1]
            along = along + np.maximum(beyond, 0.0) * max(plan.x[-1, 3], 0.0)
            s = along - np.interp(h[0], times, plan.x[:, 0]) + x0[0]
        return np.column_stack([theta, self.track.curvature_at(s)])

    def predictor_state(self, observation) -> np.ndarray:
        return np.asarray(observation[3:6], dtype=float)

    def predictor_control(self, observation, applied) -> np.ndarray:
        return np.asarray(observation[6:8], dtype=float)

    def plan_controls(self, plan) -> np.ndarray:
        return plan.x[:-1, 6:8]

    def applied_control(self, plan) -> np.ndarray:
        c = self.settings
        # what the plan expects at the next PREDICTED_PERIODS measurements (node 0 lies
        # the delay after this one), to score the model's prediction along the run
        times = np.concatenate([[0.0], np.cumsum(c.intervals)])
        ahead = np.arange(1, PREDICTED_PERIODS + 1) * c.dt - self.delay
        self._predicted.append(np.stack([np.interp(ahead, times, plan.x[:, i])
                                         for i in range(plan.x.shape[1])], axis=-1))
        return np.clip(np.asarray(plan.u[0], dtype=float), [0.5, -c.delta_max],
                       [c.omega_max, c.delta_max])

    # --- judging -----------------------------------------------------------------------------
    def score(self, states, applied) -> Score:
        c = self.settings
        # the measured states (the MPC's are the delay-compensated ones)
        measured = np.asarray(self._observed) if len(self._observed) == len(states) else states
        bounds = self._bounds(measured[:-1, 0])
        terms = frenet.safety_terms(measured[:-1], applied, bounds, c.weights)
        safety = float(sum(v.sum() for v in terms.values()))
        progress = float(measured[-1, 0] - measured[0, 0])
        n = measured[:, 1]
        left, right = self.track.widths_at(measured[:, 0])
        touching = (n > left - c.margin) | (-n > right - c.margin)
        exits = int(np.sum(np.diff(touching.astype(int)) > 0) + touching[0])
        outside = bool(np.any((n > left) | (-n > right)))
        laps = lap_times(measured[:, 0], c.dt, self.track.length)
        fastest = np.sort(laps)[:max(1, int(round(0.8 * len(laps))))] if len(laps) else laps
        cost = -progress + safety
        finite = bool(np.isfinite(cost))
        predicted = self._prediction_errors(measured)
        return Score(cost if finite else float("inf"), finite and not outside, {
            "safety": safety, "progress": progress, "track_exits": float(exits),
            "lap_time": float(fastest.mean()) if len(fastest) else float("nan"),
            "laps": float(len(laps)), "speed": float(np.mean(measured[:, 3])),
            **{f"safety_{k}": float(v.sum()) for k, v in terms.items()}, **predicted,
            **driving_statistics(measured[:, 3:8], c.dt, c.delta_max)})

    def _prediction_errors(self, measured: np.ndarray) -> dict[str, float]:
        """RMS over the run of each plan's error against the measured states
        :data:`PREDICTED_PERIODS` periods later (the model's prediction under the MPC's own
        driving, which the predictors were not trained on)."""
        k = PREDICTED_PERIODS
        steps = len(self._predicted) - k
        if steps <= 0 or len(measured) < len(self._predicted) + 1:
            return {f"predicted_{name}_rmse": float("nan") for name, _ in _SCORED}
        ahead = np.asarray([self._predicted[t][-1] for t in range(steps)])
        truth = measured[k:k + steps]
        return {f"predicted_{name}_rmse": float(np.sqrt(np.mean((ahead[:, i] - truth[:, i])
                                                                 ** 2)))
                for name, i in _SCORED}

    def oracle(self, name, theta_const, plant) -> HeldOracle:
        """``l_r`` that puts the model's front load ``m g l_r / L`` on the plant's current
        front load, held over the horizon (on ``const_l``'s θ)."""
        index = SINGLE_TRACK.parameter_index("l_r")

        def adjust(theta, hidden):
            theta[index] = hidden["fz_front"] * WHEELBASE / (MASS * GRAVITY)
            return theta

        return HeldOracle(theta_const, self.settings.n_nodes, plant, adjust)

    def describe_initial(self, initial) -> str:
        return f"{self.tracks[int(initial[0])].name}, s0 = {initial[1]:.1f} m"
