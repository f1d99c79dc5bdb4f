"""``improve``'s report: ``report.md`` per seed and across seeds, and ``cost_by_round.png``
(:mod:`hypermpc.experiment.improve` runs the rounds)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from hypermpc._io import atomic_write_json, atomic_write_text

__all__ = ["render_improve", "render_improve_seeds", "write"]


def write(out: Path, results: dict, controllers, title: str, render: Callable,
          spread: bool = False) -> None:
    """``improve.json``, ``cost_by_round.png`` and ``report.md`` (by ``render``) in ``out``;
    ``spread``: the rounds hold statistics across seeds (``improve --seeds``)."""
    from hypermpc.evaluation.figures import plot_cost_by_round

    atomic_write_json(out / "improve.json", results)
    rounds = results["rounds"]
    if spread:  # the figure's lines: the means, their band the spread across seeds
        rounds = [{"round": r["round"], "held_out": {
            n: {"cost_mean": m["cost_mean"]["mean"], "cost_std": m["cost_mean"]["std"],
                "success_rate": m["success_rate"]["mean"]}
            for n, m in r["held_out"].items() if m["cost_mean"]["mean"] is not None},
            "closed_loop": {
            n: {"error_mean": m["error_mean"]["mean"], "error_std": m["error_mean"]["std"]}
            for n, m in r["closed_loop"].items() if m["error_mean"]["mean"] is not None}}
            for r in rounds]
    plot_cost_by_round(out / "cost_by_round.png", rounds, controllers, title=title,
                       spread="training seeds" if spread else "episodes")
    atomic_write_text(out / "report.md", render(results))


def _closing(results: dict) -> list[str]:
    lines = []
    if results["failed_jobs"]:
        lines += ["", "Failed jobs: " + "; ".join(f"`{n}`: {e}"
                                                  for n, e in results["failed_jobs"].items())]
    return lines + ["", "![held-out cost by round](cost_by_round.png)", "",
                    f"Total {results['timing']['total_s']:.0f} s. Raw numbers: "
                    "`improve.json`.", ""]


def _intro(results: dict, spread: str) -> list[str]:
    s = results["settings"]
    return [f"Task `{results['task']}`; {s['episodes']} closed-loop episodes per controller "
            "and round from training initial conditions, fine-tuning on the "
            f"{s['future']} controls"
            + (f", each logged episode {s['log_weight']}×" if s.get("log_weight", 1) > 1 else "")
            + ("" if s.get("lr") is None else f", learning rate {s['lr']:g}")
            + (", θ_const held at the offline run's" if s.get("freeze_theta_const") else "")
            + (", a round's fine-tuned run kept only if it drove that round's training "
               "episodes at a lower mean cost and no lower success (*kept*)"
               if s.get("accept") == "better" else "")
            + "; held-out: " + (f"{s['held_out']} of " if s.get("held_out") else "")
            + "the task's initial conditions. Per round "
            "and controller: the held-out cost mean (success, episodes with a failed solve), "
            "the error on the original data's test split (*test*) and on the data of the "
            f"held-out closed loop itself (*closed loop*){spread}.", ""]


def render_improve(results: dict) -> str:
    """``report.md`` of an ``improve`` run: per round and controller the held-out cost,
    success and failed solves, the error on the original test split and on the held-out
    closed loop's data."""
    names = results["settings"]["controllers"]
    gated = results["settings"].get("accept") == "better"
    columns = "cost | test | closed loop" + (" | kept" if gated else "")
    lines = [f"# {results['system']} — learning from the closed loop ({results['preset']} "
             f"preset, training seed {results.get('seed', 0)})", "", *_intro(results, ""),
             "| round | " + " | ".join(f"`{n}` {columns}" for n in names)
             + " |", "|---|" + ("---|" * (4 if gated else 3)) * len(names)]
    for row in results["rounds"]:
        cells = []
        for n in names:
            m, p = row["held_out"].get(n), row["prediction"].get(n)
            c = row.get("closed_loop", {}).get(n)
            cells.append("—" if m is None else f"{m['cost_mean']:.4g} "
                         f"({100 * m['success_rate']:.0f} %, "
                         f"{100 * m['solver_failure_rate']:.0f} %)")
            cells += ["—" if v is None else f"{v['error_mean']:.4g}" for v in (p, c)]
            if gated:
                a = row.get("acceptance", {}).get(n)
                cells.append("—" if a is None else
                             f"{'yes' if a['accepted'] else 'no'} ({a['candidate_cost']:.4g} "
                             f"vs {a['current_cost']:.4g})")
        lines.append(f"| {row['round']} | " + " | ".join(cells) + " |")
    return "\n".join(lines + _closing(results))


def render_improve_seeds(results: dict) -> str:
    """``report.md`` of ``improve --seeds``: the numbers of :func:`render_improve` as mean
    ± std across the training seeds."""
    names = results["settings"]["controllers"]
    gated = results["settings"].get("accept") == "better"

    def pm(stat: dict | None, fmt: str = ".4g", scale: float = 1.0) -> str:
        if stat is None or stat["mean"] is None:
            return "—"
        spread = ".2g" if fmt.endswith("g") else fmt
        return f"{scale * stat['mean']:{fmt}} ± {scale * stat['std']:{spread}}"

    lines = [f"# {results['system']} — learning from the closed loop ({results['preset']} "
             f"preset, training seeds {', '.join(map(str, results['seeds']))})", "",
             *_intro(results, "; mean ± std across the training seeds, each seed's own "
                     "report in `seed_S/`"),
             "| round | controller | cost | success [%] | failed solves [%] | test | "
             "closed loop |" + (" kept [share of seeds] |" if gated else ""),
             "|---|---|---|---|---|---|---|" + ("---|" if gated else "")]
    for row in results["rounds"]:
        for n in names:
            m = row["held_out"].get(n, {})
            lines.append(
                f"| {row['round']} | `{n}` | {pm(m.get('cost_mean'))} | "
                f"{pm(m.get('success_rate'), '.0f', 100)} | "
                f"{pm(m.get('solver_failure_rate'), '.0f', 100)} | "
                f"{pm(row['prediction'].get(n, {}).get('error_mean'))} | "
                f"{pm(row['closed_loop'].get(n, {}).get('error_mean'))} |"
                + (f" {pm(row.get('acceptance', {}).get(n, {}).get('accepted'), '.2f')} |"
                   if gated else ""))
    return "\n".join(lines + _closing(results))
