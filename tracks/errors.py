"""The one error type for a bad track file: names the file, the row or field, and the reason."""

from __future__ import annotations

from pathlib import Path


class TrackFileError(ValueError):
    """A track file that cannot be used; ``str()`` is one line: ``file: row N: field: reason``."""

    def __init__(self, path: str | Path | None, reason: str, *, row: int | None = None,
                 field: str | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.row = row
        self.field = field
        self.reason = reason
        parts = [str(self.path) if self.path is not None else "<track>"]
        if row is not None:
            parts.append(f"row {row}")
        if field is not None:
            parts.append(field)
        parts.append(reason)
        super().__init__(": ".join(parts))
