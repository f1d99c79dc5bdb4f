"""Data layer: dataset schemas, loading/saving logged episodes, splits and windows."""

from hypermpc.data.loading import Dataset, Episode, load_dataset, save_dataset
from hypermpc.data.schema import DataError, DatasetSchema, DataWarning, find_schema_file
from hypermpc.data.windows import Windows, make_windows, split_episodes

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
]
