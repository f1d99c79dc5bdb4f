"""``reproduce --seeds``: one experiment per training seed on one pool, and the summary
across seeds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hypermpc.experiment.jobs import Job
from hypermpc.experiment.system import Preset, System

__all__ = ["prefixed", "seeds_payload", "across_seeds"]


def across_seeds(values: list, seeds: list[int]) -> dict:
    """``mean``, ``std`` (population), ``n`` and ``per_seed`` of one number over training
    seeds; a seed's ``None`` (its job failed) is left out of the statistics."""
    have = [float(v) for v in values if v is not None]
    return {"mean": float(np.mean(have)) if have else None,
            "std": float(np.std(have)) if have else None, "n": len(have),
            "per_seed": dict(zip(map(str, seeds), values, strict=True))}


def prefixed(jobs: list[Job], prefix: str) -> list[Job]:
    """``jobs`` named ``prefix + name`` (one seed's jobs beside another's in one pool)."""
    if not prefix:
        return jobs
    return [replace(j, name=prefix + j.name, after=tuple(prefix + a for a in j.after))
            for j in jobs]


def seeds_payload(system: System, preset: Preset, payloads: dict[int, dict],
                  data_seed: int) -> dict:
    """Mean and standard deviation across seeds of every predictor's test error, every
    controller's summary and every number of the system's tabular sections (rows of
    numbers, e.g. ``anticipation``), with the per-seed values (``results.json`` of a
    ``--seeds`` run).

    A number a seed lacks (its job failed) is left out of that row's statistics; ``n`` says
    how many seeds a row has.
    """
    seeds = list(payloads)

    def stats(values: list) -> dict:
        return across_seeds(values, seeds)

    def section(key: str, fields: tuple[str, ...]) -> dict:
        names = list(dict.fromkeys(n for p in payloads.values() for n in p.get(key, {})))
        return {n: {f: stats([payloads[s].get(key, {}).get(n, {}).get(f) for s in seeds])
                    for f in fields} for n in names}

    out = {"system": system.name, "preset": preset.name, "seeds": seeds,
           "data_seed": data_seed, "folders": {str(s): f"seed_{s}" for s in seeds},
           "prediction": section("prediction", ("error_mean", "error_median",
                                                "improvement_pct"))}
    for task in system.tasks:
        key = system.results_key(task.name)
        metrics = dict.fromkeys(f"{k}_mean" for p in payloads.values()
                                for m in p.get(key, {}).values() for k in m.get("metrics", []))
        out[key] = section(key, ("cost_mean", "success_rate", "solver_failure_rate",
                                 "solve_ms_p95", *metrics))
    for extra in system.sections:  # a table of rows of numbers: each number across seeds
        rows = [p[extra.key] for p in payloads.values() if isinstance(p.get(extra.key), dict)]
        if rows and all(isinstance(r, dict) for t in rows for r in t.values()):
            fields = tuple(dict.fromkeys(
                f for t in rows for r in t.values() for f, v in r.items()
                if isinstance(v, int | float) and not isinstance(v, bool)))
            if fields:
                out[extra.key] = section(extra.key, fields)
    labels = list(dict.fromkeys(c["label"] for p in payloads.values() for c in p["checks"]))
    out["checks"] = [{"label": label,
                      "met": {str(s): next((c["met"] for c in p["checks"]
                                            if c["label"] == label), None)
                              for s, p in payloads.items()}} for label in labels]
    failed = {f"seed_{s}/{n}": e for s, p in payloads.items()
              for n, e in p.get("failed_jobs", {}).items()}
    if failed:
        out["failed_jobs"] = failed
    return out
