"""Tables as data: a section builds a :class:`Table` of cells, the engine renders it.

A system's report code says what the rows and columns are; how a table is written in
markdown is decided here once, for every section of every system.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Table", "fmt", "code"]


def fmt(value, spec: str = ".4g") -> str:
    """A number for a table, ``—`` for a missing one."""
    return "—" if value is None else format(value, spec)


def code(name: str) -> str:
    """A predictor, controller or run name as a table shows it (inline code)."""
    return f"`{name}`"


@dataclass(frozen=True)
class Table:
    """Column titles and rows of cells (text, as the report shows them).

    Raises:
        ValueError: a row has another number of cells than there are columns.
    """

    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "columns", tuple(self.columns))
        object.__setattr__(self, "rows", tuple(tuple(row) for row in self.rows))
        for row in self.rows:
            if len(row) != len(self.columns):
                raise ValueError(f"table row {row} has {len(row)} cells for the "
                                 f"{len(self.columns)} columns {self.columns}")

    def markdown(self) -> list[str]:
        """The table's markdown lines: header, separator, one line per row."""
        return [_line(self.columns), "|" + "---|" * len(self.columns),
                *(_line(row) for row in self.rows)]


def _line(cells) -> str:
    return "| " + " | ".join(cells) + " |"
