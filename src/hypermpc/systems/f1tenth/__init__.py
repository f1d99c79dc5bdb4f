"""F1TENTH car: the real driving logs (the paper's appendix D.3), their schema, a fixed split."""

from hypermpc.systems.f1tenth.data import (
    DEFAULT_CSV_RELATIVE,
    F1TENTH_HISTORY,
    F1TENTH_HORIZON,
    F1TENTH_RUN_IDS,
    F1TENTH_SPLIT,
    F1TENTH_STRIDE,
    SAMPLE_TIME,
    f1tenth_schema,
    find_default_csv,
    load_f1tenth,
)

__all__ = [
    "DEFAULT_CSV_RELATIVE",
    "F1TENTH_HISTORY",
    "F1TENTH_HORIZON",
    "F1TENTH_RUN_IDS",
    "F1TENTH_SPLIT",
    "F1TENTH_STRIDE",
    "SAMPLE_TIME",
    "f1tenth_schema",
    "find_default_csv",
    "load_f1tenth",
]
