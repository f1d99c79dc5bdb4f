"""The quadrotor with a rope-suspended payload (the paper's drone table and figure).

Paper settings (appendix C and Tables 12–14; the authors' code where they are silent, e.g.
the strides and state weights): horizon 100 samples at 100 Hz, strides 5 / 10, state weights
x, y 1, z 10, vx, vy 0.1, vz 1; HyperPM 8 control points, GRU 16, 8 features, σ_robust 0.05,
batch 128; HD_l GRU 16 + 2×128; res one layer of 32 (tanh) adding frame forces; ``hd_l_res``
and ``hyperpm_res`` predict the forces on top of the trained ``res``. A history of 100 samples
(the authors' code: 25), chosen on the validation split over three training seeds. Choices:
``docs/drone.md``."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.ndimage import uniform_filter1d

from hypermpc.evaluation.figures import plot_parameter_trajectories
from hypermpc.evaluation.mpc_figures import plot_paths_3d
from hypermpc.experiment import (
    Check,
    ClosedLoop,
    ClosedLoopFigure,
    DataSource,
    Option,
    Oracle,
    Preset,
    Section,
    Study,
    System,
)
from hypermpc.experiment.anticipation import Anticipation, anticipation_section
from hypermpc.experiment.figures import pick_windows, rollout_figure
from hypermpc.experiment.report import fmt
from hypermpc.models import QUADROTOR
from hypermpc.models.quadrotor import GRAVITY, PAYLOAD_MASS
from hypermpc.predictors import (
    HyperDynamicsConfig,
    HyperPMConfig,
    ObserverConfig,
    PredictorSpec,
    ResidualConfig,
)
from hypermpc.systems.drone.data import generate_drone_data
from hypermpc.systems.drone.study import DEFAULTS, rope_length_study
from hypermpc.systems.drone.tracking import Tracking, TrackingConfig
from hypermpc.training import TrainConfig

__all__ = ["DRONE_SYSTEM", "PAPER", "QUICK", "TINY", "BASE_OF"]

_PAPER = {"const_l": 0.0655, "hd_l": 0.0252, "hyperpm": 0.0176, "res": 0.0186,
          "hd_l_res": 0.0184, "hyperpm_res": 0.0164}
"""The paper's drone prediction table (errors; improvements are against the same base)."""
BASE_OF = {"const_l": "const_l", "hd_l": "const_l", "dob": "const_l", "hyperpm": "const_l",
           "hyperpm_eac": "const_l", "hyperpm_dob": "const_l", "res": "res", "hd_l_res": "res",
           "hyperpm_res": "res"}
"""Each predictor's ``const_l`` of the same dynamics model (nominal or residual)."""

_HYPERPM = HyperPMConfig(n_control_points=8, gru_size=16, features=8, hidden2=64,
                         delta_max=10.0, sigma_robust=0.05, band=3, last_point_on_const=True)
_RES = ResidualConfig(hidden=(32,), outputs=(7, 8, 9), inputs=tuple(range(3, 13)),
                      use_controls=False)
_HD = HyperDynamicsConfig(16, 128)
_DOB = ObserverConfig(samples=5)
"""The disturbance observer pools the last 5 history intervals (50 ms)."""
_N_REG = 0.0
"""HyperPM's L1 penalty on the deviations. The paper has no drone table; the authors'
default 0.05 weighs |Δθ| in newtons here (additive forces) and holds the horizontal forces
at θ_const. The sweep that chose 0 is in docs/drone.md."""


def _predictors(hyperpm: HyperPMConfig, batch: int | None = None) -> tuple[PredictorSpec, ...]:
    specs = (
        PredictorSpec("const_l", "long", 128, init_from=None),
        PredictorSpec("hd_l", "long", 128, architecture=_HD),
        PredictorSpec("dob", "long", 128, architecture=_DOB),
        PredictorSpec("hyperpm", "long", 128, n_reg=_N_REG, architecture=hyperpm),
        PredictorSpec("hyperpm_eac", "long", 128, n_reg=_N_REG,
                      architecture=replace(hyperpm, use_planned_controls=False)),
        PredictorSpec("hyperpm_dob", "long", 128, n_reg=_N_REG,
                      architecture=replace(hyperpm, observer=_DOB)),
        PredictorSpec("res", "long", 128, architecture=_RES),
        PredictorSpec("hd_l_res", "long", 128, architecture=_HD, init_from="res",
                      residual=_RES),
        PredictorSpec("hyperpm_res", "long", 128, n_reg=_N_REG, architecture=hyperpm,
                      init_from="res", residual=_RES))
    return specs if batch is None else tuple(replace(s, batch_size=batch) for s in specs)


_WINDOWS = dict(history=100, horizon=100, stride_train=5, stride_val=10, stride_test=5)
_EXTRAS = (PredictorSpec("hyperpm_free_end", "long", 128, n_reg=_N_REG,
                         architecture=replace(_HYPERPM, last_point_on_const=False)),)
"""HyperPM whose last control point is free (not forced to θ_const): trained by name, the
measurement that chose the default is in docs/drone.md."""
PAPER = Preset("paper", train=TrainConfig(epochs=2000), predictors=_predictors(_HYPERPM),
               n_episodes=300, extras=_EXTRAS, **_WINDOWS)
QUICK = Preset("quick", train=TrainConfig(epochs=12, steps_per_epoch=150, lr=5e-3,
                                          lr_schedule="cosine"),
               predictors=_predictors(_HYPERPM), n_episodes=300,
               steps={"const_l": (6, 100), "hd_l_res": (8, 150), "hyperpm_res": (8, 150)},
               extras=_EXTRAS, **_WINDOWS)
"""1800 steps per network model (1200 for the two on the residual model, whose steps cost
4–8 times more), a cosine decay from 5e-3 (docs/drone.md)."""
TINY = Preset("tiny", history=5, horizon=20, stride_train=20, stride_val=40, stride_test=40,
              train=TrainConfig(epochs=2, steps_per_epoch=3, lr=2e-3),
              predictors=_predictors(_HYPERPM, batch=16), n_episodes=10)
"""For tests: a few episodes, a short horizon, a handful of steps."""


def _needed_force(velocity: np.ndarray, rope: np.ndarray, dt: float) -> np.ndarray:
    """``[..., T, 3]`` the force the nominal model (vehicle + payload as one mass) needs:
    the rope's pull on the vehicle plus ``m_p (v̇ + g e_z)`` (docs/drone.md), averaged over
    90 ms (a rope snapping taut is an impulse: one sample of hundreds of newtons)."""
    accel = np.gradient(velocity, dt, axis=-2)
    force = rope + PAYLOAD_MASS * (accel + np.array([0.0, 0.0, GRAVITY]))
    return uniform_filter1d(force, size=9, axis=-2, mode="nearest")


def _window_force(windows, dt: float) -> np.ndarray:
    rope = np.stack([windows.extras[f"rope_f{c}"] for c in "xyz"], axis=-1)
    return _needed_force(windows.states[..., 7:10], rope, dt)


def _as_theta(force: np.ndarray, n_params: int) -> np.ndarray:
    """``[..., 3]`` forces as ``[..., P]`` θ rows (NaN where no force)."""
    out = np.full(force.shape[:-1] + (n_params,), np.nan)
    out[..., [QUADROTOR.parameter_names.index(f) for f in ("fx", "fy", "fz")]] = force
    return out


_FORCES = tuple(QUADROTOR.parameter_names.index(f) for f in ("fx", "fy", "fz"))
_NEEDED = "needed: rope + m_p(v̇ + g)"


def _figures(ctx) -> list:
    dt = ctx.dataset.schema.sample_time
    w = next(iter(ctx.evaluations.values()))["windows"]
    needed = _window_force(w, dt)
    # windows where the payload swings most, one per episode (no model's error looked at):
    # by the payload's horizontal offset from the vehicle, not by the force, whose largest
    # spread comes from the impulse of a rope snapping taut
    offset = np.stack([w.extras[f"payload_{c}"] for c in "xy"], axis=-1) - w.states[..., :2]
    chosen = pick_windows(-offset.std(axis=1).sum(axis=1), w.episode, 3)
    labels = [f"test window {i} (episode {w.episode[i]}, start {w.start[i]})" for i in chosen]
    paths = [rollout_figure(ctx, chosen, labels, margin=0.1, states=(0, 1, 2, 7, 8, 9),
                            relative=(0, 1, 2))]
    for name in ("hyperpm", "hd_l"):
        if name in ctx.evaluations:
            r = ctx.evaluations[name]
            t = np.arange(w.horizon) * dt
            theta = r["theta_half"][chosen][:, ::2] if r["theta_half"].shape[1] > 1 else \
                np.repeat(r["theta_half"][chosen], w.horizon, axis=1)
            paths.append(plot_parameter_trajectories(
                ctx.fig_dir / f"{name}_forces.png", t, theta, QUADROTOR.parameter_names,
                None, "", np.asarray(r["predictor"].theta_const), labels, show=_FORCES,
                needed=_as_theta(needed[chosen], QUADROTOR.n_params), needed_label=_NEEDED,
                needed_quantile=0.02, label=name,
                title=f"{name}'s forces over the horizon vs the force the nominal model needs"))
    tracked = ctx.closed_loop.get(TRACKING.name)
    if tracked:
        paths.append(_paths_figure(ctx, tracked))
    return paths


def _paths_figure(ctx, tracked: dict):
    """The first tracking episode in 3-D: reference, vehicle and payload per controller."""
    task = TRACKING.task(TRACKING.settings_for(ctx.preset.name),
                         ctx.dataset.subset(ctx.split["test"]))
    shown = [n for n in ("const_l", "hyperpm", "oracle") if n in tracked] or list(tracked)[:3]
    first = tracked[shown[0]]["episodes"][0]
    task.begin_episode(first.x0)
    reference = np.stack([task.reference(k)[0, :3] for k in range(first.states.shape[0])])
    paths = {}
    for name in shown:
        e = tracked[name]["episodes"][0]
        payload = np.stack([e.hidden[f"payload_{c}"] for c in "xyz"], axis=-1)
        paths[name] = (e.states[:, :3], payload)
    return plot_paths_3d(ctx.fig_dir / "mpc_tracking_3d.png", reference, paths,
                         title=f"Tracking, {task.describe_initial(first.x0)}: vehicle (solid) "
                         "and payload (dotted)")


ANTICIPATION = Anticipation(
    truth=lambda windows, dt: _as_theta(_window_force(windows, dt), QUADROTOR.n_params),
    groups=(("horizontal", ("fx", "fy")), ("vertical", ("fz",))),
    predictors=("const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac", "hyperpm_dob"),
    note="The truth is the force the nominal model needs: the rope's pull plus m_p(v̇ + g), "
    "averaged over 90 ms. The residual variants' forces add to their network's own and are "
    "not scored.")


def _closed_loop_needed(episode, period: float) -> np.ndarray:
    rope = np.stack([episode.hidden[f"rope_f{c}"] for c in "xyz"], axis=-1)
    force = _needed_force(episode.states[:, 7:10], rope, period)[:-1]
    return _as_theta(force, QUADROTOR.n_params)


def _by_base(ctx) -> dict | None:
    pred = ctx.payload["prediction"]
    out = {}
    for name, base in BASE_OF.items():
        if name in pred and base in pred:
            ours, ref = pred[name]["error_mean"], pred[base]["error_mean"]
            paper = _PAPER.get(name)
            out[name] = {"base": base, "error": ours, "improvement_pct": 100 * (ref - ours) / ref,
                         "paper_error": paper, "paper_improvement_pct": None if paper is None
                         else 100 * (_PAPER[base] - paper) / _PAPER[base]}
    return out or None


def _render_by_base(rows: dict, results: dict) -> list[str]:
    lines = ["| base model | predictor | error | improvement vs the base's `const_l` [%] | "
             "paper error | paper improvement [%] |", "|---|---|---|---|---|---|"]
    for name, r in rows.items():
        base = "nominal" if r["base"] == "const_l" else "residual"
        lines.append(f"| {base} | `{name}` | {r['error']:.4g} | {r['improvement_pct']:.2f} | "
                     f"{fmt(r['paper_error'])} | {fmt(r['paper_improvement_pct'], '.2f')} |")
    return lines + ["", "The residual model's `const_l` is `res` (the network with constant "
                    "forces); `hyperpm_eac` is HyperPM without the planned thrusts."]


def _relative(ctx) -> dict | None:
    mpc = ctx.payload.get("mpc")
    if not mpc or "const_l" not in mpc:
        return None
    ref = mpc["const_l"]["cost_mean"]
    return {n: {"cost_relative_to_const_l": m["cost_mean"] / ref,
                "position_rmse_median": m.get("position_rmse_median")} for n, m in mpc.items()}


def _render_relative(rows: dict, results: dict) -> list[str]:
    lines = ["| controller | cost / `const_l`'s | position RMSE (median) [m] |", "|---|---|---|"]
    lines += [f"| `{n}` | {r['cost_relative_to_const_l']:.3f} | "
              f"{fmt(r['position_rmse_median'], '.3f')} |" for n, r in rows.items()]
    return lines + ["", "The paper's figure: `hyperpm` ≈ 0.91 of `const_l`'s cost, below the "
                    "oracle's and `hd_l`'s, for both base models."]


TRACKING = ClosedLoop(
    name="tracking", title="Trajectory tracking with HyperMPC (the paper's drone figure)",
    task=Tracking, needs_data=True,
    settings={"quick": TrackingConfig(n_episodes=3), "paper": TrackingConfig(n_episodes=30),
              "tiny": TrackingConfig(n_nodes=20, episode_s=0.4, n_episodes=1, cost_from_s=0.1,
                                     plant_timestep=1e-3)},
    controllers=("const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac", "hyperpm_dob", "oracle",
                 "res", "hd_l_res", "hyperpm_res", "oracle_res"),
    oracles=(Oracle("oracle", "const_l"), Oracle("oracle_res", "res")),
    options=(Option("--nodes", "MPC shooting intervals (× dt).", "n_nodes", int, 2),
             Option("--seconds", "Episode length, s.", "episode_s", float, 0.1),
             Option("--rope-length", "The plant's rope length, m.", "rope_length", float, 1e-3),
             Option("--method", "MPC solver.", "method", ("rti", "sqp", "ipopt"))),
    checks=(Check("hyperpm", "<=", 0.95, "const_l", metric="cost_mean", paper=0.91),
            Check("hyperpm", "<", 1.0, "oracle", metric="cost_mean"),
            Check("hyperpm", "<=", 0.05, metric="solver_failure_rate", paper=0.0)),
    figure=ClosedLoopFigure(channels=((0, "x − x_ref [m]"), (1, "y − y_ref [m]"),
                                      (2, "z − z_ref [m]")),
                            relative_to_reference=True, parameters_of="hyperpm",
                            parameter_rows=_FORCES, needed=_closed_loop_needed,
                            needed_label=_NEEDED))

DRONE_SYSTEM = System(
    name="drone", title="Quadrotor with a rope-suspended payload — prediction and tracking",
    model=QUADROTOR, state_weights=(1, 1, 10, 0, 0, 0, 0, 0.1, 0.1, 1, 0, 0, 0),
    presets={"quick": QUICK, "paper": PAPER, "tiny": TINY},
    data=DataSource(generate=generate_drone_data, options=(
        Option("--rope-length", "Rope length L, m (the paper: 1).", "rope_length", float, 1e-3),
        Option("--rope", "Rope model: the paper's massless tendon or a chain of links.",
               "rope", ("tendon", "chain")),
        Option("--episode-seconds", "Episode length, s.", "episode_s", float, 1.0))),
    reference="const_l",
    table=("const_l", "hd_l", "dob", "hyperpm", "hyperpm_eac", "hyperpm_dob", "res",
           "hd_l_res", "hyperpm_res"),
    paper={n: {"error": e} for n, e in _PAPER.items()},
    paper_title="\"Long-horizon prediction error for drone with payload\"",
    description="MuJoCo quadrotor (1.325 kg) with a 0.5 kg payload on a 1 m rope attached at "
    "its centre of mass; 20 s flights of a cascaded PID along random altitude and attitude "
    "references.",
    checks=(Check("hyperpm", "<", 1.0, "hd_l", paper=0.698),
            Check("hd_l", "<", 1.0, "const_l", paper=0.385),
            Check("hyperpm_res", "<", 1.0, "res", paper=0.882),
            Check("hyperpm", ">=", 0.5, metric="r2_horizontal", section="anticipation")),
    tasks=(TRACKING,),
    sections=(Section("prediction_by_base", "Prediction by base model (paper: drone table)",
                      _by_base, _render_by_base),
              anticipation_section(ANTICIPATION),
              Section("tracking_relative", "Tracking cost relative to `const_l` (paper: drone "
                      "figure)", _relative, _render_relative)),
    figures=_figures, docs="docs/drone.md",
    studies=(Study("rope-length", "prediction against rope length (paper C.5) and tracking with "
                   "other lengths than trained", rope_length_study, options=(
                       Option("--lengths", "Rope lengths of the datasets, m (comma-separated).",
                              "lengths", str),
                       Option("--predictors", "Predictors trained at each length.",
                              "predictors", str),
                       Option("--train-length", "Length whose models fly the other lengths, m.",
                              "train_length", float, 1e-3),
                       Option("--fly-lengths", "The plant's rope lengths for tracking, m.",
                              "fly_lengths", str)), defaults=DEFAULTS),))
