"""Data layer: dataset schemas, loading/saving logged episodes, splits and windows."""

from hypermpc.data.loading import PLANNED_FILE, Dataset, Episode, load_dataset
from hypermpc.data.saving import save_dataset
from hypermpc.data.schema import DataError, DatasetSchema, DataWarning, find_schema_file
from hypermpc.data.windows import (
    FutureControls,
    Windows,
    concat_windows,
    make_windows,
    split_episodes,
)

__all__ = [
    "DataError",
    "DataWarning",
    "DatasetSchema",
    "find_schema_file",
    "Episode",
    "Dataset",
    "load_dataset",
    "save_dataset",
    "split_episodes",
    "Windows",
    "make_windows",
    "FutureControls",
    "concat_windows",
    "PLANNED_FILE",
]
