"""Closed-loop episodes saved as a dataset of the predictor's model (``control
--log-data``, the rounds of ``improve``)."""

from __future__ import annotations

from pathlib import Path

from hypermpc.training.run_config import RunConfig

__all__ = ["SUMMARY_FILE", "save_closed_loop_data"]

SUMMARY_FILE = "summary.json"
"""Beside a logged dataset: the summary of the closed loop that drove it (``improve
--accept better`` compares a candidate with it)."""


def save_closed_loop_data(folder: Path, episodes, task, config: RunConfig) -> Path:
    """Closed-loop episodes (run with ``keep_data``) as a dataset of the predictor's model:
    one row per sample its history was fed (states and controls as it recorded them), the
    plant's hidden signals as extras and the planned controls the predictor was given
    (``planned.npz``).

    Raises:
        ConfigError: the episodes' rows are not at the run's sample time (a control period
            that is not a whole number of samples, or samples inside it that the plant does
            not report): they would not window like its training data.
    """
    from hypermpc.data import DatasetSchema, save_dataset
    from hypermpc.errors import ConfigError
    from hypermpc.mpc.closed_loop_data import dataset_episodes

    per_period = task.period / config.sample_time
    rows = len(episodes[0].predictor_controls) / max(len(episodes[0].applied), 1)
    if abs(per_period - round(per_period)) > 1e-9 or abs(rows - per_period) > 1e-9:
        raise ConfigError(f"the task's control period {task.period} s holds {per_period:g} of "
                          f"the run's {config.sample_time} s samples, but its episodes log "
                          f"{rows:g} a period: they would not window like the training data")
    model = task.model
    data = dataset_episodes(episodes, config.sample_time)
    schema = DatasetSchema(model=model.name, sample_time=config.sample_time,
                           states={n: n for n in model.state_names},
                           controls={n: n for n in model.control_names},
                           extras={n: n for n in data[0].extras})
    return save_dataset(folder, data, schema)
