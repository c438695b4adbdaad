"""Errors raised by the real-data readers."""

from __future__ import annotations

from pathlib import Path


class DataFormatError(ValueError):
    """A data file does not follow its documented format.

    The message names the file and, where known, the 1-based line number, the
    offending content and what was expected, e.g.
    ``biwi_eth.txt:17: expected 4 columns 'frame_id ped_id x y', got 3: '780 1.0 8.46'``.
    """

    def __init__(self, path: str | Path, message: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class DataNotFoundError(FileNotFoundError):
    """A dataset file or folder that a reader needs is missing."""
