"""Why did a swing-up episode fail? Replay the plans the controller gave up on.

Runs one episode of the pendulum swing-up with a trained controller, keeping every step's
plan, and finds the steps where the controller *abandoned* a plan that went over the top
(the previous step's plan reached the upright within ``--look-ahead`` seconds, this step's
does not). For the first of them (or ``--at STEP``) it plays the abandoned plan's torques
on the simulator from the same state — would the plan have worked? — and asks every model
in ``--models`` what those torques do, from the step that abandoned it (the history the
controller saw then) and from the step before. The gear contact during the look-ahead is
printed beside it: a model that is wrong exactly while the gears are apart is wrong about
the unseen state.

    python examples/swingup_episode.py runs/quick/runs --controller hyperpm --episode 11

``RUNS`` is the folder of run directories that ``hypermpc reproduce pendulum`` writes
(``<out>/runs``). The episode's initial state comes from the swing-up's seeded draw
(``--seed``, the preset's 42 by default), so ``--episode 11`` is the 12th episode of
``results.json``. ``docs/pendulum.md`` ("The episode HyperPM loses") explains what the
output shows.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from hypermpc.mpc.closed_loop import make_controller, run_episode
from hypermpc.systems.pendulum.swingup import SwingUp, SwingUpConfig

UPRIGHT_TOL = 0.2  # rad from an odd multiple of π counts as "over the top"


def reaches_top(q: np.ndarray) -> bool:
    """Whether an angle trajectory comes within UPRIGHT_TOL of the upright."""
    return bool(np.any(np.cos(np.asarray(q)) <= -np.cos(UPRIGHT_TOL)))


def abandoned_steps(plans, look_ahead_nodes: int) -> list[int]:
    """Steps whose plan no longer reaches the top while the previous step's plan did."""
    over = [reaches_top(p.x[1:look_ahead_nodes + 1, 0]) for p in plans]
    return [t for t in range(1, len(over)) if over[t - 1] and not over[t]]


def replay(task, initial, applied: np.ndarray, torques: np.ndarray):
    """The plant's states and gear contact when it gets ``applied`` and then ``torques``."""
    plant = task.make_plant()
    obs = plant.reset(task.begin_episode(initial))
    for u in applied:
        obs = plant.step(u)
    states, contact = [task.predictor_state(obs)], [plant.hidden().get("contact", np.nan)]
    for tau in torques:
        obs = plant.step(np.array([tau]))
        states.append(task.predictor_state(obs))
        contact.append(plant.hidden().get("contact", np.nan))
    return np.asarray(states), np.asarray(contact)


def predict(run, history_states, history_controls, x0, torques) -> np.ndarray:
    """A trained model's rollout of ``torques`` from ``x0`` after the given history;
    ``run`` is ``(predictor, config)`` as :func:`~hypermpc.training.checkpoint.load_run`
    returns them."""
    import jax.numpy as jnp

    from hypermpc.training.core import Batch, parameter_basis, predict_batch

    predictor, config = run
    n = min(config.horizon, len(torques) + 1)
    hist_x = np.asarray(history_states)[-config.history:]
    hist_u = np.asarray(history_controls)[-config.history:]
    planned = np.zeros((config.horizon, 1))
    planned[:n - 1, 0] = torques[:n - 1]
    target = np.zeros((config.horizon, x0.shape[0]))
    target[0] = x0
    batch = Batch(*(jnp.asarray(a[None], jnp.float32)
                    for a in (hist_x, hist_u, planned, target)))
    basis = jnp.asarray(parameter_basis(predictor.n_control_points, config.horizon - 1),
                        jnp.float32)
    states, _, _ = predict_batch(predictor, batch, basis, config.sample_time, n - 1)
    return np.asarray(states)[0]


def farthest(q: np.ndarray, direction: float) -> float:
    """The angle farthest along ``direction`` (±1: the way the dropped plan went over)."""
    return float(direction * np.max(direction * np.asarray(q)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", type=Path, help="folder of run directories (<reproduce out>/runs)")
    ap.add_argument("--controller", default="hyperpm", help="run that controls the episode")
    ap.add_argument("--episode", type=int, default=0, help="episode index (0-based)")
    ap.add_argument("--seed", type=int, default=None, help="initial-state seed [preset's]")
    ap.add_argument("--models", default="const_s,const_l,hd_l,hyperpm,hyperpm_eac",
                    help="comma-separated runs whose predictions are compared")
    ap.add_argument("--at", type=int, default=None,
                    help="the abandoning step to look at [the first one]")
    ap.add_argument("--look-ahead", type=float, default=1.5, help="seconds, default 1.5")
    ap.add_argument("--nodes", type=int, default=None, help="MPC intervals [preset's]")
    ap.add_argument("--seconds", type=float, default=None, help="episode length [preset's]")
    args = ap.parse_args(argv)

    settings = SwingUpConfig()
    for field, value in (("seed", args.seed), ("n_nodes", args.nodes),
                         ("episode_s", args.seconds)):
        if value is not None:
            settings = replace(settings, **{field: value})
    settings = replace(settings, n_episodes=max(settings.n_episodes, args.episode + 1))
    task = SwingUp(settings)
    initial = task.initial_conditions()[args.episode]
    plant = task.make_plant()
    controller = make_controller(task, args.runs / args.controller, plant)
    episode = run_episode(controller, plant, task, initial, keep_plans=True)
    q_end, dq_end = episode.states[-1, :2]
    print(f"{args.controller}, episode {args.episode} ({task.describe_initial(initial)}): "
          f"{'success' if episode.success else 'no success'}, cost {episode.cost:.2f}, "
          f"final q {q_end:.2f} rad, dq {dq_end:.2f} rad/s, {episode.failed_steps} failed "
          "solves")

    from hypermpc.training.checkpoint import load_run

    models = [m.strip() for m in args.models.split(",") if m.strip()]
    runs = {m: load_run(args.runs / m) for m in models}
    history = max(config.history for _, config in runs.values())
    look = int(round(args.look_ahead / settings.dt))
    # from the first step with a full history for every model's prediction
    steps = [t for t in abandoned_steps(episode.plans, look) if t > history]
    contact = episode.hidden.get("contact")
    print(f"steps that abandoned a plan over the top within {args.look_ahead:g} s: "
          f"{len(steps)}" + (f" (gears apart at {int(np.sum(contact[steps] < 0.5))} of them)"
                             if contact is not None and steps else "")
          + (f": {', '.join(map(str, steps))}" if steps else ""))
    if args.at is not None:
        steps = [args.at]
    if not steps:
        print("nothing to replay: the controller never gave up a plan that went over the top")
        return 0
    at = steps[0]
    if not history < at < len(episode.plans):
        print(f"--at {at}: must be a step from {history + 1} (the models' history) to "
              f"{len(episode.plans) - 1}", file=sys.stderr)
        return 2
    plan = episode.plans[at - 1]
    torques = np.clip(plan.x[1:look + 2, 2], -settings.tau_max, settings.tau_max)
    real, real_contact = replay(task, initial, episode.applied[:at - 1], torques)
    q_plan = plan.x[1:look + 1, 0]
    top = int(np.argmax(np.cos(q_plan) <= -np.cos(UPRIGHT_TOL)))
    direction = float(np.sign(q_plan[top] - plan.x[0, 0]) or 1.0)
    model_x = episode.states[:, :2]
    print(f"\nstep {at}: the plan of step {at - 1} (torques {torques[0]:+.2f} … "
          f"{torques[look - 1]:+.2f}) dropped; its torques on the simulator from step "
          f"{at - 1}: farthest q {farthest(real[:look, 0], direction):.2f} rad "
          f"({'over the top' if reaches_top(real[:look, 0]) else 'short of the top'}); "
          f"gears apart in {100 * np.mean(real_contact[:look] < 0.5):.0f} % of the "
          "look-ahead")
    print(f"\nfarthest q [rad] along the plan's way over, within {args.look_ahead:g} s of "
          "the plan's step")
    print(f"{'model':14s} {'from step':>9s} {'model':>8s}  verdict  {'simulator':>9s}")
    for name in models:
        for start in (at - 1, at):
            off = start - (at - 1)
            pred = predict(runs[name], model_x[:start], episode.applied[:start],
                           real[off], torques[off:])
            n = min(look - off, pred.shape[0])
            print(f"{name:14s} {start:9d} {farthest(pred[:n, 0], direction):8.2f}  "
                  f"{'over ' if reaches_top(pred[:n, 0]) else 'short'}    "
                  f"{farthest(real[off:off + n, 0], direction):9.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
