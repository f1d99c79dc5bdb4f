"""Tables as data: a section builds a :class:`Table` of cells, the engine renders it.

A system's report code says what the rows and columns are; how a table is written (markdown
for the report, CSV or JSON for other tools) is decided here once, for every section of
every system.
"""

from __future__ import annotations

import csv
import io
import json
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

    def csv(self) -> str:
        """The table as CSV text: a header line, one line per row (RFC 4180 quoting)."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(self.columns)
        writer.writerows(self.rows)
        return out.getvalue()

    def records(self) -> list[dict[str, str]]:
        """One ``{column: cell}`` mapping per row."""
        return [dict(zip(self.columns, row, strict=True)) for row in self.rows]

    def json(self) -> str:
        """The rows as a JSON list of ``{column: cell}`` objects."""
        return json.dumps(self.records(), ensure_ascii=False)


def _line(cells) -> str:
    return "| " + " | ".join(cells) + " |"
