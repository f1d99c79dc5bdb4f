"""``improve --accept better``: a round's fine-tuned run replaces the current one only if
it drives the round's training initial conditions better.

Fine-tuning on closed-loop data lowers the prediction error on that data, but a lower
error is not a lower closed-loop cost (``docs/pendulum.md`` measured the two apart). The
gate compares the two on what the controller is for, on initial conditions that no
held-out evaluation uses: the candidate drives the same episodes the current run logged
this round (same seed, same count), and it is accepted when its success rate is at least
the current run's and its mean cost is lower. The round's run is then a copy of the
chosen one, so every later job (the held-out loop, the next round's logs and
fine-tuning) reads it where it reads an ungated round's run.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

from hypermpc._io import atomic_write_json
from hypermpc.experiment.logged_data import SUMMARY_FILE

if TYPE_CHECKING:
    from hypermpc.experiment.job_functions import ControlJob

__all__ = ["Acceptance", "GateJob", "HeldOutJob", "better", "gate_job", "held_out_job",
           "DECISION_FILE"]

DECISION_FILE = "acceptance.json"
"""In a gated round's run: what the gate compared and chose."""


class Acceptance(StrEnum):
    """Which fine-tuned runs become the next round's.

    ``ALWAYS``: every one (plain data aggregation). ``BETTER``: one whose success on the
    round's training initial conditions is at least the current run's and whose mean cost
    there is lower; otherwise the current run goes on to the next round.
    """

    ALWAYS = "always"
    BETTER = "better"


@dataclass(frozen=True)
class GateJob:
    """Drive the candidate on the current run's logged episodes and keep the better run.

    Attributes:
        control: the candidate's closed loop (a :class:`ControlJob` with the log job's
            seed and episode count; its ``run_dir`` is the candidate).
        current: the run that logged this round's episodes.
        current_summary: that log job's summary file
            (:data:`hypermpc.experiment.logged_data.SUMMARY_FILE`).
        out: the round's run folder: a copy of the chosen run with :data:`DECISION_FILE`.
    """

    control: ControlJob
    current: str
    current_summary: str
    out: str


@dataclass(frozen=True)
class HeldOutJob:
    """A gated round's held-out loop (:func:`held_out_job`).

    Attributes:
        control: the round's held-out closed loop (logged to ``control.log_data``).
        previous_log: the previous round's held-out log (with its summary).
    """

    control: ControlJob
    previous_log: str


def better(candidate: dict, current: dict) -> bool:
    """The rule of :attr:`Acceptance.BETTER` on two closed loops' summaries."""
    return (candidate["success_rate"] >= current["success_rate"]
            and candidate["cost_mean"] < current["cost_mean"])


def gate_job(job: GateJob) -> dict:
    """Run the gate; returns the decision (``accepted``, both summaries). A round whose
    run folder is already written returns its recorded decision (a resumed ``improve``)."""
    from hypermpc.experiment.job_functions import control_job

    out = Path(job.out)
    if (out / DECISION_FILE).exists():
        return json.loads((out / DECISION_FILE).read_text())
    current = json.loads(Path(job.current_summary).read_text())
    candidate = control_job(replace(job.control, log_data=None))["summary"]
    accepted = better(candidate, current)
    decision = {"accepted": accepted, "rule": Acceptance.BETTER.value,
                "candidate": _brief(candidate), "current": _brief(current),
                "candidate_run": job.control.run_dir, "current_run": job.current}
    tmp = out.with_name(f".{out.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(job.control.run_dir if accepted else job.current, tmp)
    atomic_write_json(tmp / DECISION_FILE, decision)
    tmp.rename(out)  # the round's run appears whole, with its decision, or not at all
    return decision


def _brief(summary: dict) -> dict:
    return {k: summary[k] for k in ("cost_mean", "success_rate", "solver_failure_rate")}


def held_out_job(job: HeldOutJob) -> dict:
    """The round's held-out loop; where the gate kept the current run, the previous
    round's loop drove the same weights from the same initial conditions (the loops are
    deterministic), so its log and summary are copied instead of driven again."""
    from hypermpc.experiment.job_functions import control_job

    decision = json.loads((Path(job.control.run_dir) / DECISION_FILE).read_text())
    previous = Path(job.previous_log)
    if decision["accepted"] or not (previous / SUMMARY_FILE).exists():
        return control_job(job.control)
    out = Path(job.control.log_data)
    tmp = out.with_name(f".{out.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(previous, tmp)
    shutil.rmtree(out, ignore_errors=True)  # a log of an interrupted try
    tmp.rename(out)
    return {"summary": json.loads((out / SUMMARY_FILE).read_text()), "copied_from": str(previous)}
