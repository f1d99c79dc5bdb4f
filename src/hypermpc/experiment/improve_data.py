"""What the closed loop of each ``improve`` round drives like: the distribution of its
held-out episodes' states and controls against the original training data's
(``OUT/data_by_round.json``), for the docs' "what changed per round".

The held-out loops start from the same initial conditions in every round, so a change in
their distribution is the fine-tuned model's doing, not the initial states'.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hypermpc._io import atomic_write_json

__all__ = ["DATA_FILE", "data_by_round", "from_improve", "signal_stats"]

DATA_FILE = "data_by_round.json"

AT_MAX = 0.98
"""A control is at its maximum when its magnitude is at least this share of the original
training data's largest."""


def signal_stats(states: np.ndarray, controls: np.ndarray, state_names: Sequence[str],
                 control_names: Sequence[str], control_max: np.ndarray) -> dict:
    """Per signal: the 95th percentile of its magnitude (``abs_p95``) and its standard
    deviation; per control also the share of samples at its maximum (``at_max``: magnitude
    ≥ :data:`AT_MAX` × ``control_max``)."""
    out = {}
    for names, values in ((state_names, states), (control_names, controls)):
        for j, name in enumerate(names):
            out[name] = {"abs_p95": float(np.percentile(np.abs(values[:, j]), 95)),
                         "std": float(np.std(values[:, j]))}
    for j, name in enumerate(control_names):
        out[name]["at_max"] = float(np.mean(np.abs(controls[:, j]) >= AT_MAX * control_max[j]))
    return out


def _stack(episodes) -> tuple[np.ndarray, np.ndarray]:
    return (np.concatenate([e.states for e in episodes]),
            np.concatenate([e.controls for e in episodes]))


def data_by_round(system, preset, original: Path, folders: dict[int, dict[str, Path]],
                  out: Path | None = None) -> dict:
    """The original training split's statistics (``original``) and, per round and
    controller, those of the held-out loop's logged episodes (``rounds`` → ``R`` →
    controller); written to ``out`` (a folder) as :data:`DATA_FILE` when given.

    Args:
        folders: round → controller → the folder of that round's held-out log (a round or
            controller whose folder is missing is left out).
    """
    from hypermpc.data import load_dataset
    from hypermpc.experiment.splits import load_system_data

    model = system.model
    dataset, split = load_system_data(system, original, preset)
    train_ids = set(split["train"])
    train = [e for e in dataset.episodes if e.id in train_ids]
    states, controls = _stack(train)
    control_max = np.max(np.abs(controls), axis=0)
    names = (model.state_names, model.control_names)
    result = {"signals": {"states": list(model.state_names),
                          "controls": list(model.control_names)},
              "at_max_share": AT_MAX,
              "original": signal_stats(states, controls, *names, control_max), "rounds": {}}
    for r, by_name in sorted(folders.items()):
        row = {}
        for name, folder in by_name.items():
            if (Path(folder) / "schema.json").exists():
                row[name] = signal_stats(*_stack(load_dataset(folder, model).episodes), *names,
                                         control_max)
        result["rounds"][str(r)] = row
    if out is not None:
        atomic_write_json(Path(out) / DATA_FILE, result)
    return result


def from_improve(folder: Path, system=None) -> dict:
    """:func:`data_by_round` of one training seed's ``improve`` folder (its
    ``improve.json`` names the system, preset, data and controllers), written beside it;
    ``system``: the system itself (default: the registered one of that name)."""
    import json

    from hypermpc.experiment.registry import get_system

    folder = Path(folder)
    results = json.loads((folder / "improve.json").read_text())
    system = system if system is not None else get_system(results["system"])
    names = results["settings"]["controllers"]
    logs = {r["round"]: {n: folder / f"round_{r['round']}" / "held_out" / n for n in names}
            for r in results["rounds"]}
    return data_by_round(system, system.preset(results["preset"]), Path(results["data"]), logs,
                         out=folder)
