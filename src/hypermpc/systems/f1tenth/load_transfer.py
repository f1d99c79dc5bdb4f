"""Longitudinal load transfer: the paper's interpretability check of HyperPM's l_r(t).

The single-track model loads the front axle with the static ``F_zf = m g l_r / L``
(:func:`hypermpc.models.car.front_normal_force`). Physically (paper, interpretability
section, after Balkwill 2018) braking and accelerating shift load between the axles::

    F_zf = (m g l_r,const − m h_cg a_x) / L,        a_x = v̇_x − r v_y

with the centre-of-gravity height ``h_cg`` and the longitudinal acceleration ``a_x`` of the
body (``v̇_x`` is the body-frame derivative; ``− r v_y`` removes the rotation of the frame).
HyperPM can only move ``l_r``, so if it has learnt load transfer its ``F_zf`` correlates
with ``− a_x``. Everything here is pure NumPy/SciPy on arrays; the report code reads the
logs and the trained runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

from hypermpc.evaluation.figures import plot_load_transfer
from hypermpc.models.car import GRAVITY, MASS, WHEELBASE, front_normal_force

__all__ = [
    "SAVGOL_WINDOW",
    "SAVGOL_ORDER",
    "longitudinal_acceleration",
    "physical_front_normal_force",
    "CgHeightFit",
    "fit_cg_height",
    "series_by_absolute_time",
    "pearson",
    "analyse",
    "load_transfer_figure",
    "CG_HEIGHT_PLAUSIBLE",
    "CG_HEIGHT_REFERENCE",
]

CG_HEIGHT_PLAUSIBLE = (0.01, 0.15)
"""Range [m] of centre-of-gravity heights we call plausible for a 1/8-scale car."""
CG_HEIGHT_REFERENCE = 0.05
"""An assumed, typical CG height [m] of the car: only the size of the physical load transfer
drawn for reference in the figure and compared with the fitted one (not a measurement)."""

SAVGOL_WINDOW = 41
"""Savitzky–Golay window for ``v̇_x`` [samples]: 0.41 s at 100 Hz. With order 3 its
derivative passes 93 % at 2 Hz, 72 % at 3 Hz and 6 % at 5 Hz: it keeps the driving content
and removes what HyperPM's 8-point parameter spline over 0.85 s cannot follow (why this
window: ``docs/f1tenth.md``)."""
SAVGOL_ORDER = 3
"""Polynomial order of the Savitzky–Golay fit (exact for cubic signals)."""


def longitudinal_acceleration(v_x: np.ndarray, v_y: np.ndarray, r: np.ndarray, dt: float,
                              window: int = SAVGOL_WINDOW, order: int = SAVGOL_ORDER
                              ) -> np.ndarray:
    """Body-frame longitudinal acceleration ``a_x = v̇_x − r v_y`` of one run [m/s²].

    ``v̇_x`` is the Savitzky–Golay derivative of ``v_x``; ``r`` and ``v_y`` are smoothed with
    the same filter so that the three terms have the same delay (none: the filter is
    centred) and bandwidth.

    Args:
        v_x, v_y: ``[T]`` body-frame velocities of one contiguous run [m/s].
        r: ``[T]`` yaw rate [rad/s].
        dt: sample time [s].
        window: filter window [samples], odd, ``> order``; shortened to the run's length.
        order: polynomial order.

    Returns:
        ``[T]`` a_x [m/s²] at the same samples (polynomial end handling at the run's ends).

    Raises:
        ValueError: if the arrays differ in shape or the run is shorter than ``order + 2``.
    """
    v_x, v_y, r = (np.asarray(a, dtype=float) for a in (v_x, v_y, r))
    if not (v_x.shape == v_y.shape == r.shape) or v_x.ndim != 1:
        raise ValueError(f"v_x, v_y, r must be 1-D of one shape, got {v_x.shape}, "
                         f"{v_y.shape}, {r.shape}")
    window = min(window, v_x.size if v_x.size % 2 else v_x.size - 1)
    if window <= order:
        raise ValueError(f"a run of {v_x.size} samples is too short for a Savitzky–Golay "
                         f"derivative of order {order}")
    dv_x = savgol_filter(v_x, window, order, deriv=1, delta=dt, mode="interp")
    smooth = [savgol_filter(a, window, order, mode="interp") for a in (v_y, r)]
    return dv_x - smooth[1] * smooth[0]


def physical_front_normal_force(l_r_const: float, a_x: np.ndarray, h_cg: float
                                ) -> np.ndarray:
    """``F_zf = (m g l_r,const − m h_cg a_x) / L`` [N] (paper's load-transfer equation).

    Args:
        l_r_const: static distance centre of gravity → rear axle [m].
        a_x: longitudinal acceleration [m/s²], any shape.
        h_cg: centre-of-gravity height [m].
    """
    return (MASS * GRAVITY * l_r_const - MASS * h_cg * np.asarray(a_x)) / WHEELBASE


@dataclass(frozen=True)
class CgHeightFit:
    """Least-squares centre-of-gravity height that maps ``a_x`` to a front load.

    Attributes:
        h_cg: fitted height [m] with ``l_r,const`` held at the given value (the paper's
            equation as written).
        h_cg_free: fitted height [m] when the static ``l_r`` is fitted too (robust to an
            offset of the predicted ``l_r`` against ``l_r,const``).
        l_r_static_free: the static ``l_r`` of that two-parameter fit [m].
        rms_residual: RMS of ``F_zf − F_zf,phys(h_cg)`` [N].
        n_samples: samples in the fit.
    """

    h_cg: float
    h_cg_free: float
    l_r_static_free: float
    rms_residual: float
    n_samples: int


def fit_cg_height(f_zf: np.ndarray, a_x: np.ndarray, l_r_const: float) -> CgHeightFit:
    """Fit ``h_cg`` so that :func:`physical_front_normal_force` matches ``f_zf``.

    Args:
        f_zf: ``[N]`` front normal force to explain [N] (HyperPM's ``m g l_r(t) / L``).
        a_x: ``[N]`` longitudinal acceleration at the same samples [m/s²].
        l_r_const: static ``l_r`` [m] of the physical equation.

    Raises:
        ValueError: for mismatched shapes, non-finite values or ``a_x`` without variation.
    """
    f_zf, a_x = np.asarray(f_zf, dtype=float).ravel(), np.asarray(a_x, dtype=float).ravel()
    if f_zf.shape != a_x.shape or f_zf.size < 3:
        raise ValueError(f"f_zf and a_x need one shape of >= 3 samples, got {f_zf.shape} "
                         f"and {a_x.shape}")
    if not (np.all(np.isfinite(f_zf)) and np.all(np.isfinite(a_x))):
        raise ValueError("f_zf and a_x must be finite")
    if np.ptp(a_x) == 0:
        raise ValueError("a_x is constant: the centre-of-gravity height is not identifiable")
    # F_zf − m g l_r,const / L = h_cg · (− m a_x / L): one regressor, no intercept
    x = -MASS * a_x / WHEELBASE
    y = f_zf - MASS * GRAVITY * l_r_const / WHEELBASE
    h_cg = float(x @ y / (x @ x))
    (slope, intercept), *_ = np.linalg.lstsq(np.stack([x, np.ones_like(x)], axis=1), f_zf,
                                              rcond=None)
    residual = f_zf - physical_front_normal_force(l_r_const, a_x, h_cg)
    return CgHeightFit(h_cg=h_cg, h_cg_free=float(slope),
                       l_r_static_free=float(intercept * WHEELBASE / (MASS * GRAVITY)),
                       rms_residual=float(np.sqrt(np.mean(residual**2))),
                       n_samples=int(f_zf.size))


def series_by_absolute_time(values: np.ndarray, starts: np.ndarray,
                            max_lead: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Turn per-window horizon trajectories of one run into one time series of the run.

    A window starting at sample ``s`` predicts ``values[j, k]`` for the absolute sample
    ``s + k`` (``k`` = lead, 0 … H−1). Each absolute sample gets the mean over the windows
    that cover it with lead ``k < max_lead``. With ``max_lead`` = the window stride, every
    sample has exactly one value — the freshest forecast, made at most ``stride − 1``
    samples earlier; with ``None`` all leads are averaged.

    Args:
        values: ``[N, H]`` per-window values of one run (e.g. l_r over the horizon).
        starts: ``[N]`` absolute index of each window's first horizon sample.
        max_lead: leads to use (``None``: all ``H``).

    Returns:
        ``(samples [M], series [M])``: the covered absolute samples, increasing, and the
        averaged values there.
    """
    values, starts = np.asarray(values, dtype=float), np.asarray(starts, dtype=np.int64)
    horizon = values.shape[1]
    leads = np.arange(horizon if max_lead is None else min(max_lead, horizon))
    samples = (starts[:, None] + leads[None, :]).ravel()
    picked = values[:, leads].ravel()
    unique, inverse = np.unique(samples, return_inverse=True)
    sums = np.bincount(inverse, weights=picked)
    counts = np.bincount(inverse)
    return unique, sums / counts


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two equally long samples (NaN if one is constant)."""
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def analyse(result: dict, a_x_runs: list[np.ndarray], a_x_windows: np.ndarray,
                   l_r_const_l: float, stride: int, n_reg: float) -> dict:
    """HyperPM's front load ``m g l_r(t)/L`` against the physical load transfer.

    θ is taken at each window's horizon samples (``theta_half[:, 2k]`` = sample ``k``) and
    compared with the logged ``a_x`` at the same absolute samples of the run. A time series
    per run is assembled two ways (:func:`series_by_absolute_time`): ``freshest`` — each
    sample from the latest window covering it (lead 0 … stride − 1, the forecast an MPC
    uses in its first stages; the primary numbers) — and ``all_leads`` — the mean of every
    window's forecast of that sample (lead 0 … H − 1).

    ``h_cg`` is fitted on the pooled ``freshest`` series of all test runs with
    ``l_r,const`` = HyperPM's own θ_const (the static value its l_r(t) varies around; it
    is trained, so it drifts from ``const_l``'s, whose F_zf is the flat reference line).

    ``reference_penalty``: what an l_r modulation of the physical size (CG height
    :data:`CG_HEIGHT_REFERENCE`; ``Δ_lr = −h a_x / (g l_r)`` since F_zf ∝ l_r) would add to
    the training loss through the L1 term ``n_reg · mean |Δ|`` (mean over all P parameters).
    """
    model = result["predictor"].model
    i_lr = model.parameter_index("l_r")
    windows = result["windows"]
    theta = result["theta_half"][:, ::2]  # [N, H, P] at the state samples
    theta_const = np.asarray(result["predictor"].theta_const, dtype=float)
    l_r = theta[..., i_lr]
    l_r_static = float(theta_const[i_lr])
    series = {}
    for mode, max_lead in (("freshest", stride), ("all_leads", None)):
        runs = []
        for e in range(len(a_x_runs)):
            mask = windows.episode == e
            if not mask.any():
                continue
            samples, l_r_series = series_by_absolute_time(l_r[mask], windows.start[mask],
                                                          max_lead)
            runs.append({"run": e, "samples": samples, "l_r": l_r_series,
                         "f_zf": front_normal_force(l_r_series),
                         "a_x": a_x_runs[e][samples]})
        series[mode] = runs
    pooled = {mode: (np.concatenate([r["f_zf"] for r in runs]),
                     np.concatenate([r["a_x"] for r in runs])) for mode, runs in series.items()}
    fit = fit_cg_height(*pooled["freshest"], l_r_static)
    sign = math.copysign(1.0, fit.h_cg) if fit.h_cg != 0 else float("nan")
    f_zf_windows = front_normal_force(l_r)
    lead_corr = np.array([pearson(f_zf_windows[:, k], -a_x_windows[:, k])
                          for k in range(l_r.shape[1])])
    variation = np.std(theta / theta_const, axis=(0, 1))
    top = np.argsort(-variation)[:6]
    a_x_fresh = pooled["freshest"][1]
    delta_reference = np.abs(CG_HEIGHT_REFERENCE * a_x_fresh / (GRAVITY * l_r_static))
    return {
        "l_r_const_l": l_r_const_l,
        "f_zf_const_l": float(front_normal_force(l_r_const_l)),
        "l_r_static": l_r_static,
        "l_r_predicted": {"mean": float(l_r.mean()), "std": float(l_r.std()),
                          "min": float(l_r.min()), "max": float(l_r.max())},
        "h_cg_m": fit.h_cg,
        "h_cg_plausible": bool(CG_HEIGHT_PLAUSIBLE[0] <= fit.h_cg <= CG_HEIGHT_PLAUSIBLE[1]),
        "h_cg_free_m": fit.h_cg_free, "l_r_static_free_m": fit.l_r_static_free,
        "rms_residual_n": fit.rms_residual, "n_samples": fit.n_samples,
        "h_cg_reference_m": CG_HEIGHT_REFERENCE,
        "fraction_of_reference_load_transfer": fit.h_cg / CG_HEIGHT_REFERENCE,
        # corr(F_hpm, F_phys(h_cg)) = sign(h_cg) · corr(F_hpm, −a_x): F_phys is affine in a_x
        "pearson": {mode: sign * pearson(f, -a) for mode, (f, a) in pooled.items()},
        "pearson_vs_minus_a_x": {mode: pearson(f, -a) for mode, (f, a) in pooled.items()},
        "pearson_per_run": [pearson(r["f_zf"], -r["a_x"]) for r in series["freshest"]],
        "pearson_by_lead": lead_corr.tolist(),
        "std_f_zf_hyperpm_n": float(np.std(pooled["freshest"][0])),
        "std_f_zf_physical_reference_n": float(np.std(physical_front_normal_force(
            l_r_static, a_x_fresh, CG_HEIGHT_REFERENCE))),
        "std_a_x": float(np.std(a_x_fresh)),
        "parameter_variation": {model.parameter_names[i]: float(variation[i]) for i in top},
        "reference_mean_abs_delta_l_r": float(delta_reference.mean()),
        "reference_penalty": float(n_reg * delta_reference.mean() / model.n_params),
        "_series": series["freshest"],
    }


def load_transfer_figure(path: Path, lt: dict, run_labels: list[str], dt: float) -> Path:
    """HyperPM's F_zf over whole test runs against the physical load transfer."""
    runs = [{"t": r["samples"] * dt, "hyperpm": r["f_zf"],
             "physical": physical_front_normal_force(lt["l_r_static"], r["a_x"], lt["h_cg_m"]),
             "reference": physical_front_normal_force(lt["l_r_static"], r["a_x"],
                                                      lt["h_cg_reference_m"])}
            for r in lt["_series"]]
    return plot_load_transfer(
        path, runs, lt["f_zf_const_l"], run_labels,
        {"physical": f"physical, fitted h_cg = {lt['h_cg_m']:.4f} m",
         "reference": f"physical, assumed h_cg = {lt['h_cg_reference_m']:.2f} m",
         "hyperpm": "HyperPM: m g l_r(t) / L (freshest forecast, lead 0–4)",
         "constant": "constant model (const_l)"},
        np.asarray(lt["pearson_by_lead"]), dt)
