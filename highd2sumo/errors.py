"""Errors that name the file, the field and what was expected."""

from __future__ import annotations

from pathlib import Path


class DatasetFormatError(ValueError):
    """A source file of a dataset that does not match its format (every reader's errors are one)."""


class HighDFormatError(DatasetFormatError):
    """A HighD-format file that does not match the format.

    ``str(err)`` reads ``FILE: column 'C', row R (track T): PROBLEM; expected EXPECTED``
    with the parts that are known.
    """

    def __init__(
        self,
        file: str | Path,
        problem: str,
        *,
        column: str | None = None,
        row: int | None = None,
        track: int | None = None,
        expected: str | None = None,
    ) -> None:
        self.file = str(file)
        self.problem = problem
        self.column = column
        self.row = row
        self.track = track
        self.expected = expected
        where = []
        if column is not None:
            where.append(f"column '{column}'")
        if row is not None:
            where.append(f"row {row}")
        if track is not None:
            where.append(f"track {track}")
        msg = f"{self.file}: " + (", ".join(where) + ": " if where else "") + problem
        if expected is not None:
            msg += f"; expected {expected}"
        super().__init__(msg)


class ScenarioError(ValueError):
    """A converted scenario folder that is missing, stale or malformed."""
