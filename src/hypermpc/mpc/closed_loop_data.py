"""Closed-loop episodes as data: what HyperMPC met, in the dataset format, to train on.

A closed-loop episode run with ``keep_data`` (:func:`hypermpc.mpc.closed_loop.run_episode`)
holds the states the predictor's history recorded, the controls applied, the plant's hidden
signals and, at every step, the planned controls the predictor was given. As dataset
episodes they load, window and train like any other data; windows may take either the
applied or the planned controls as their future (:class:`hypermpc.data.FutureControls`).
"""

from __future__ import annotations

import numpy as np

from hypermpc.data import Episode
from hypermpc.mpc.episodes import EpisodeResult

__all__ = ["dataset_episodes", "SampleLog"]


class SampleLog:
    """What the predictor's history was fed during an episode, sample by sample: its state
    and control, the plant's hidden signals and the planned controls of the step the sample
    belongs to (shifted by the samples since that step)."""

    def __init__(self):
        self.states, self.controls, self.hidden, self.planned = [], [], [], []

    def add(self, state, control, hidden: dict, planned: np.ndarray, offset: int = 0) -> None:
        """One sample ``offset`` samples after its control step's."""
        self.states.append(np.asarray(state, dtype=float))
        self.controls.append(np.asarray(control, dtype=float))
        self.hidden.append(hidden)
        if offset:  # the plan as it stands that many samples later, held at its end
            planned = np.concatenate([planned[offset:], np.repeat(planned[-1:], offset, 0)])
        self.planned.append(np.asarray(planned, dtype=np.float32))

    def fields(self, final_state) -> dict:
        """The :class:`EpisodeResult` fields of the log, the state after the last sample
        appended."""
        keys = self.hidden[0] if self.hidden else {}
        return {"predictor_states": np.asarray([*self.states, np.asarray(final_state, float)]),
                "predictor_controls": np.asarray(self.controls),
                "sample_hidden": {k: np.array([h[k] for h in self.hidden], dtype=float)
                                  for k in keys},
                "planned": np.asarray(self.planned, np.float32)}


def dataset_episodes(episodes: list[EpisodeResult], sample_time: float, prefix: str = ""
                     ) -> list[Episode]:
    """Closed-loop episodes (run with ``keep_data``) as dataset episodes of the predictor's
    model, one row per sample the predictor's history was fed (every control step, and the
    samples inside a period where the plant reports them): the state, the predictor's
    control there, the plant's hidden signals and the planned controls the predictor had
    been given; the final state (after the last sample) has no control and is left out.
    Ids are ``prefix`` followed by the episode's index.

    Raises:
        ValueError: an episode was run without ``keep_data``.
    """
    out = []
    for k, e in enumerate(episodes):
        if e.predictor_states is None or e.planned is None or e.predictor_controls is None:
            raise ValueError("dataset_episodes needs episodes run with keep_data=True")
        n = len(e.predictor_controls)
        out.append(Episode(f"{prefix}{k}", np.arange(n) * sample_time,
                           e.predictor_states[:n], e.predictor_controls,
                           {name: v[:n] for name, v in e.sample_hidden.items()},
                           planned=e.planned))
    return out
