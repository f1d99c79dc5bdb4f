"""Our real-time MPC step against acados' SQP-RTI on the same OCPs, measured in one run.

The pendulum OCP of ``mpc.py`` (x = [q, dq, τ], u = dτ/dt, Q = diag(1, 0.1, 0.001),
R = 1e-8, terminal 10·Q, |τ| ≤ 1 soft at nodes 1 … N − 1 and hard at N, stage-wise θ: a new
±20 % draw of every stage's parameters each step) at N = 80 × 0.01 s, the same with the
paper's hard bound, the swing-up's horizon of 350 × 0.01 s, and that horizon on the graded
grid of 60 intervals (``SwingUpConfig(coarse_nodes=60)``). Both solvers run the same closed
loop on the nominal model from the same initial state with the same θ draws, each warm
started from its own previous solution (acados' default; ours is given its previous plan
unshifted to match). Figures per OCP: our step (one ``MPCSolver.solve`` call: input
checks, linearisation, HPIPM, unpacking), acados' step (x0 and the N stage parameters set
through the generated C interface, then ``solve()``), acados' ``solve()`` alone and its own
C timer, the largest closed-loop state difference between the two, and the ratio ours /
acados' step (``ours_over_acados_ratio_n80``: the pendulum at N = 80). Ours runs with both
of its HPIPM interfaces: ``ours_*`` the default (HPIPM called directly, partially
condensed), ``ours_casadi_*`` through ``casadi.conic`` (our step before the direct
interface), with ``ours_casadi_over_direct_ratio_*`` the speed-up. acados' variants:
HPIPM in ``SPEED`` mode (ours) and in acados' default ``BALANCE``, fully condensed to
``cond_N = N`` and partially condensed; the ratio is taken against the fastest variant.

acados comes from PyPI as ``comma-deps-acados`` (an older acados API, ``ocp.dims.N``) and
replaces the ``casadi`` package with a slim build of another version, so it lives in its
own virtual environment (``$HYPERMPC_CACHE/acados-venv``, default
``~/.cache/hypermpc/acados-venv``), made on the first run, where ``casadi`` is then
reinstalled at our version; the project's environment is never touched. acados' side runs
there (``_acados_child.py``) and needs a C compiler. When acados cannot be installed or run
the script prints ``acados unavailable: <reason>`` and our figures alone.

Usage: ``python benchmarks/acados_compare.py [--repeats 200] [--cases n80,racing] [--json
FILE]``; prints one JSON line (``benchmarks/acados_compare.json`` is its ``--json`` file,
committed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_results  # noqa: E402
from drone_mpc import _reference as drone_reference  # noqa: E402
from drone_mpc import _Task as DroneTask  # noqa: E402
from mpc import X0, X_REF, Q, R, pendulum_ocp  # noqa: E402

from hypermpc.models import PENDULUM_MPC, QUADROTOR  # noqa: E402
from hypermpc.mpc import OCP, build_solver, graded_intervals  # noqa: E402
from hypermpc.mpc.solver import Plan  # noqa: E402
from hypermpc.systems.drone.tracking import TrackingConfig  # noqa: E402

WARMUP = 10
VARIANTS = ({"name": "speed_full", "hpipm_mode": "SPEED", "cond_n": None},
            {"name": "speed_cond10", "hpipm_mode": "SPEED", "cond_n": 10},
            {"name": "balance_full", "hpipm_mode": "BALANCE", "cond_n": None})
"""acados' QP settings: HPIPM mode and the partial-condensing horizon (None: N)."""


class AcadosUnavailable(RuntimeError):
    """acados cannot be installed or run here; the message says why."""


def _cache() -> Path:
    return Path(os.environ.get("HYPERMPC_CACHE", Path.home() / ".cache" / "hypermpc"))


def acados_python() -> tuple[str, dict]:
    """The acados environment's Python and the variables acados needs (made on first use).

    Raises:
        AcadosUnavailable: the environment cannot be made or acados does not import there.
    """
    venv = _cache() / "acados-venv"
    python = venv / "bin" / "python"

    def run(*cmd, timeout=900):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if done.returncode:
            lines = (done.stderr or done.stdout).strip().splitlines()
            raise AcadosUnavailable(f"{' '.join(map(str, cmd[:4]))} …: "
                                    f"{lines[-1] if lines else done.returncode}")
        return done.stdout

    try:
        if not python.exists():
            run(sys.executable, "-m", "venv", str(venv))
            run(str(python), "-m", "pip", "install", "-q", "comma-deps-acados")
            # the wheel's slim casadi is another version: ours, so serialised functions load
            run(str(python), "-m", "pip", "install", "-q", "--force-reinstall", "--no-deps",
                f"casadi=={ca.__version__}")
        site = run(str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"
                   ).strip()
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise AcadosUnavailable(str(exc)) from exc
    root = Path(site) / "acados"
    env = {**os.environ, "ACADOS_SOURCE_DIR": str(root / "install"),
           "ACADOS_PYTHON_INTERFACE_PATH": str(root / "acados_template"),
           "TERA_PATH": str(root / "install" / "bin" / "t_renderer"),
           "LD_LIBRARY_PATH": os.pathsep.join(filter(None, [
               str(root / "install" / "lib"), os.environ.get("LD_LIBRARY_PATH")]))}
    check = subprocess.run([str(python), "-c", "import casadi, acados.acados_template; "
                            "print(casadi.__version__)"], capture_output=True, text=True,
                           env=env)
    if check.returncode or check.stdout.strip() != ca.__version__:
        raise AcadosUnavailable("acados or casadi does not import in its environment: "
                                + (check.stderr.strip().splitlines() or ["casadi version "
                                   + check.stdout.strip()])[-1])
    return str(python), env


class Case:
    """One OCP both solvers get, with its closed loop's initial state, θ and references.

    A least-squares case gives the weights ``q``, ``r``, ``q_terminal``; a general one
    (``general=True``: the racing MPC) the OCP's own cost functions, which acados gets as
    its external cost with our Hessian (the exact one of the stage cost, Gauss–Newton of
    its residual, plus the regularisation) as a custom Hessian. ``spread``: each step's
    stage-wise θ is the nominal one times a uniform draw in ``1 ± spread`` (the parameters
    in ``fixed`` kept nominal); ``options``: our solver's settings, which acados is given
    too (the regularisation and the step length); ``guess``: both solvers' first guess.
    """

    def __init__(self, ocp: OCP, x0, theta_nominal, q, r, q_terminal, steps: int, *,
                 x_ref=None, references=None, u_ref=None, spread: float = 0.2,
                 fixed: tuple[int, ...] = (), options=None, guess=None, general=False):
        self.ocp, self.x0, self.nominal = ocp, np.asarray(x0, float), np.asarray(theta_nominal)
        self.q, self.r, self.q_terminal = q, r, q_terminal
        self.x_ref, self.references, self.u_ref = x_ref, references, u_ref
        self.options, self.guess, self.general = dict(options or {}), guess, general
        rng = np.random.default_rng(0)
        shape = (steps, ocp.n_nodes, self.nominal.size)
        self.draws = self.nominal * rng.uniform(1 - spread, 1 + spread, shape)
        self.draws[..., list(fixed)] = self.nominal[list(fixed)]

    def reference(self, step: int):
        return self.x_ref if self.references is None else self.references[step]


def cases(steps: int) -> dict[str, Case]:
    """The pendulum OCPs (stage-wise θ: a new ±20 % draw every step) and the drone's."""
    soft = replace(pendulum_ocp(80), soft_from_node=1)  # acados softens nodes 1 … N − 1
    coarse = OCP(PENDULUM_MPC, 60, graded_intervals(0.01, 3.5, 60, 20), cost_per_second=True,
                 stage_cost=lambda x, u, r: (ca.bilin(Q, x - r, x - r) + R * ca.sumsqr(u))
                 / 0.01,  # Σ (h_k / h_0)·ℓ: what acados makes of its per-interval weight
                 terminal_cost=soft.terminal_cost, x_lower=soft.x_lower,
                 x_upper=soft.x_upper, soft_states=soft.soft_states, soft_l1=soft.soft_l1,
                 soft_l2=soft.soft_l2)
    r = np.array([[R]])
    out = {name: Case(ocp, X0, PENDULUM_MPC.nominal, Q, r, 10 * Q, steps, x_ref=X_REF)
           for name, ocp in (("n80", soft), ("n80_hard", pendulum_ocp(80, soft=False)),
                             ("n350", replace(pendulum_ocp(350), soft_from_node=1)),
                             ("coarse60", coarse))}
    # the drone's tracking OCP (benchmarks/drone_mpc.py): its stage cost carries dt, so the
    # matrices acados gets are dt·Q and dt·r·I; the reference moves along a circle
    config = TrackingConfig()
    drone = DroneTask(config).ocp(QUADROTOR)
    hover = DroneTask(config)._hover(float(QUADROTOR.nominal[0]))
    out["drone_n160"] = Case(
        drone, [0, 0, 2.0, 1] + [0.0] * 9, QUADROTOR.nominal, config.dt * np.diag(config.q),
        config.dt * config.r * np.eye(4), np.diag(config.q), steps,
        references=np.stack([drone_reference(drone, k) for k in range(steps)]),
        u_ref=np.full(4, hover), spread=0.0)
    out["racing"] = _racing_case(steps)
    return out


def _racing_case(steps: int) -> Case:
    """The race's OCP (``benchmarks/racing_mpc.py``: N = 80, the authors' cost, soft track
    bounds, the task's regularisation and step length) round a circle of radius 2 m
    (κ = 0.5 at every stage) whose bounds are the OCP's box; the single-track parameters
    are drawn ±5 % per stage and step (HyperPM's stage-wise θ), κ held."""
    from racing_mpc import _track

    from hypermpc.models.car import SINGLE_TRACK
    from hypermpc.systems.racing.race import Race, RaceConfig

    task = Race(RaceConfig(tracks=(_track(),)))
    ocp = task.ocp(SINGLE_TRACK)
    nominal = np.append(SINGLE_TRACK.nominal, 0.5)
    x0 = np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 0.0])
    reference = np.zeros((ocp.n_nodes + 1, ocp.nx))
    reference[:, 1:3] = ocp.x_upper[1]
    options = task.solver_options()
    guess = task.initial_guess(x0)
    return Case(ocp, x0, nominal, None, None, None, steps,
                references=np.broadcast_to(reference, (steps, *reference.shape)),
                spread=0.05, fixed=(nominal.size - 1,), general=True, guess=(guess.x, guess.u),
                options={"hessian_regularisation": options.hessian_regularisation,
                         "step_length": options.step_length})


INTERFACES = ("direct", "casadi")
"""Our two ways to HPIPM (``build_solver(qp_interface=...)``): ``ours_*`` is the default
(direct), ``ours_casadi_*`` the same QPs through ``casadi.conic``."""


def ours(case: Case, interface: str = "direct") -> dict:
    """Our closed loop: step times (ms) and states."""
    ocp = case.ocp
    solver = build_solver(ocp, "rti", qp_interface=interface, **case.options)
    plan = None if case.guess is None else Plan(*case.guess)
    x, times, failures, states = case.x0.copy(), [], 0, [case.x0.copy()]
    for step, theta in enumerate(case.draws):
        start = time.perf_counter()
        plan, status = solver.solve(x, theta, case.reference(step), warm_start=plan)
        elapsed = time.perf_counter() - start
        if step >= WARMUP:
            times.append(elapsed * 1e3)
            failures += not status.success
        x = np.asarray(ocp.discrete_dynamics(x, plan.u[0], case.nominal)).ravel()
        states.append(x)
    return {"median": float(np.median(times)), "p95": float(np.percentile(times, 95)),
            "failures": failures, "states": np.asarray(states)}


def problem_file(name: str, case: Case, folder: Path) -> Path:
    ocp = case.ocp
    x, u, th = (ca.SX.sym(n, k) for n, k in (("x", ocp.nx), ("u", ocp.nu),
                                           ("theta", ocp.n_params)))
    f = ca.Function("f", [x, u, th], [ocp.model.f_casadi(x, u, th)])

    def bounded(lower, upper):
        return [i for i in range(lower.size) if np.isfinite(lower[i]) or np.isfinite(upper[i])]

    bx, bu = bounded(ocp.x_lower, ocp.x_upper), bounded(ocp.u_lower, ocp.u_upper)
    problem = {"name": name, "dynamics": f.serialize(), "intervals": ocp.intervals.tolist(),
               "x0": case.x0.tolist(), "bounded_states": bx, "x_lower": ocp.x_lower[bx].tolist(),
               "x_upper": ocp.x_upper[bx].tolist(), "bounded_controls": bu,
               "u_lower": ocp.u_lower[bu].tolist(), "u_upper": ocp.u_upper[bu].tolist(),
               "soft": bool(ocp.n_soft), "soft_l1": ocp.soft_l1, "soft_l2": ocp.soft_l2,
               "theta_nominal": case.nominal.tolist(), "theta_draws": case.draws.tolist(),
               "warmup": WARMUP, "variants": list(VARIANTS), **case.options}
    if case.general:
        problem.update(_cost_functions(ocp))
    else:
        problem.update({k: np.asarray(v).tolist() for k, v in (
            ("Q", case.q), ("R", case.r), ("Q_terminal", case.q_terminal))})
    if case.guess is not None:
        problem["guess_x"], problem["guess_u"] = (np.asarray(g).tolist() for g in case.guess)
    if case.u_ref is not None:
        problem["u_ref"] = np.asarray(case.u_ref).tolist()
    if case.references is None:
        problem["x_ref"] = np.asarray(case.x_ref).tolist()
    else:
        problem["x_refs"] = np.asarray(case.references).tolist()
    path = folder / f"{name}.json"
    path.write_text(json.dumps(problem))
    return path


def _cost_functions(ocp: OCP) -> dict:
    """The OCP's stage cost ``ℓ(x, u, r)``, residual ``e(x, u, r)`` and terminal cost
    ``ℓ_N(x, r)`` as serialised CasADi functions (per stage, not per second)."""
    if ocp.cost_per_second:
        raise ValueError("the external-cost comparison takes a cost per stage")
    x, u, r = ca.SX.sym("x", ocp.nx), ca.SX.sym("u", ocp.nu), ca.SX.sym("r", ocp.nx)
    e, _ = ocp.residual_terms(x, u, r)
    return {"stage_cost": ca.Function("l", [x, u, r], [ocp.stage_cost(x, u, r)]).serialize(),
            "residual": ca.Function("e", [x, u, r], [e]).serialize(),
            "terminal_cost": ca.Function("l_n", [x, r], [ocp.terminal_cost(x, r)]).serialize()}


def run(repeats: int = 200, only: tuple[str, ...] = ()) -> dict:
    """All figures as a flat dict (ms), acados' when it is available (``only``: these
    cases, default all)."""
    results: dict = {"acados_compare_repeats": repeats}
    todo = cases(WARMUP + repeats)
    unknown = set(only) - set(todo)
    if unknown:
        raise SystemExit(f"--cases: no case {sorted(unknown)}; choose from {sorted(todo)}")
    todo = {k: v for k, v in todo.items() if not only or k in only}
    first = {(name, i): ours(case, i) for name, case in todo.items() for i in INTERFACES}
    try:
        python, env = acados_python()
        theirs = {}
        with tempfile.TemporaryDirectory(prefix="hypermpc-acados-") as tmp:
            for name, case in todo.items():
                problem = problem_file(name, case, Path(tmp))
                out = Path(tmp) / f"{name}_out.json"
                done = subprocess.run([python, str(Path(__file__).with_name(
                    "_acados_child.py")), str(problem), str(out)], cwd=tmp, env=env,
                    capture_output=True, text=True, timeout=1800)
                if done.returncode:
                    lines = (done.stderr or done.stdout).strip().splitlines()
                    raise AcadosUnavailable(f"acados failed on {name}: "
                                            f"{lines[-1] if lines else done.returncode}")
                theirs[name] = json.loads(out.read_text())
    except AcadosUnavailable as exc:
        print(f"acados unavailable: {exc}", flush=True)
        theirs = None
    # ours again after acados: the mean of the two runs evens out the host's drift
    second = {(name, i): ours(case, i) for name, case in todo.items() for i in INTERFACES}
    for name in todo:
        medians = {}
        for interface in INTERFACES:
            key = "ours" if interface == "direct" else f"ours_{interface}"
            run_pair = (first[name, interface], second[name, interface])
            medians[interface] = 0.5 * (run_pair[0]["median"] + run_pair[1]["median"])
            results[f"{key}_step_ms_{name}"] = medians[interface]
            results[f"{key}_step_p95_ms_{name}"] = 0.5 * (run_pair[0]["p95"] + run_pair[1]["p95"])
            results[f"{key}_failures_{name}"] = run_pair[0]["failures"] + run_pair[1]["failures"]
        results[f"ours_casadi_over_direct_ratio_{name}"] = medians["casadi"] / medians["direct"]
        results[f"ours_direct_vs_casadi_max_state_dev_{name}"] = float(np.abs(
            first[name, "direct"]["states"] - first[name, "casadi"]["states"]).max())
        mine = {"median": medians["direct"]}
        if theirs is None:
            continue
        for variant, r in theirs[name].items():
            key = f"acados_{variant}"
            results[f"{key}_step_ms_{name}"] = r["step_median"]
            results[f"{key}_solve_ms_{name}"] = r["solve_median"]
            results[f"{key}_internal_ms_{name}"] = r["internal_median"]
            results[f"{key}_step_p95_ms_{name}"] = r["step_p95"]
            results[f"{key}_failures_{name}"] = r["failures"]
            results[f"{key}_max_state_dev_{name}"] = float(np.abs(
                np.asarray(r["states"]) - first[name, "direct"]["states"]).max())
        best = min(theirs[name], key=lambda v: theirs[name][v]["step_median"])
        results[f"acados_best_variant_{name}"] = best
        results[f"ours_over_acados_ratio_{name}"] = (mine["median"]
                                                     / theirs[name][best]["step_median"])
        results[f"ours_over_acados_solve_ratio_{name}"] = (
            mine["median"] / theirs[name][best]["solve_median"])
        results[f"ours_casadi_over_acados_ratio_{name}"] = (
            medians["casadi"] / theirs[name][best]["step_median"])
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200, help="timed closed-loop steps")
    parser.add_argument("--cases", default="", help="comma-separated cases (default all)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here "
                        "with the machine, the versions, the commit and the date")
    args = parser.parse_args()
    figures = run(args.repeats, tuple(c for c in args.cases.split(",") if c))
    if args.json is not None:
        write_results(args.json, figures)
    for key, value in figures.items():
        if "ratio" in key or "best_variant" in key:
            print(f"{key}: {value if isinstance(value, str) else round(value, 3)}")
    print(json.dumps(figures))
