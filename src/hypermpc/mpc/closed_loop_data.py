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
from hypermpc.mpc.closed_loop import EpisodeResult

__all__ = ["dataset_episodes"]


def dataset_episodes(episodes: list[EpisodeResult], period: float, prefix: str = ""
                     ) -> list[Episode]:
    """Closed-loop episodes (run with ``keep_data``) as dataset episodes of the predictor's
    model: row ``t`` holds the state observed before step ``t``, the control applied over
    it, the plant's hidden signals and the planned controls the predictor was given; the
    final state (after the last step) has no control and is left out. Ids are ``prefix``
    followed by the episode's index.

    Raises:
        ValueError: an episode was run without ``keep_data``.
    """
    out = []
    for k, e in enumerate(episodes):
        if e.predictor_states is None or e.planned is None:
            raise ValueError("dataset_episodes needs episodes run with keep_data=True")
        n = len(e.applied)
        out.append(Episode(f"{prefix}{k}", np.arange(n) * period, e.predictor_states[:n],
                           e.applied, {name: v[:n] for name, v in e.hidden.items()},
                           planned=e.planned))
    return out
