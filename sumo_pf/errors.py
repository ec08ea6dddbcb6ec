"""One exception type for every bad input, so the CLI can print one line and exit 2.

Readers, converters and runners raise :class:`InputError` with as much location as they
know (file, row, column); nothing else in the package is allowed to reach the user as a
traceback for a problem in the user's data or arguments.
"""
from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """A problem with the user's input (file, arguments), not a bug in sumo-pf.

    ``row`` is 1-based and counts physical lines of the file (a header is line 1), so the
    user can open the file at that line; ``column`` is the column's name or 1-based index.
    """

    def __init__(self, message: str, *, file: str | Path | None = None,
                 row: int | None = None, column: str | int | None = None) -> None:
        self.message = message
        self.file = None if file is None else str(file)
        self.row = row
        self.column = column
        super().__init__(self.one_line())

    def one_line(self) -> str:
        where = []
        if self.file is not None:
            where.append(self.file)
        if self.row is not None:
            where.append(f"row {self.row}")
        if self.column is not None:
            where.append(f"column {self.column}")
        prefix = ", ".join(where)
        text = " ".join(self.message.split())  # always one line
        return f"{prefix}: {text}" if prefix else text
