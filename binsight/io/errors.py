"""One error type for bad input: it names the file and the field, and the CLI turns it into exit 2."""

from __future__ import annotations

from pathlib import Path


class BinsightError(Exception):
    """Bad input (file, config value, mesh) that the user must fix."""

    def __init__(self, message: str, file: str | Path | None = None, field: str | None = None):
        self.message = message
        self.file = str(file) if file is not None else None
        self.field = field
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = []
        if self.file:
            parts.append(self.file)
        if self.field:
            parts.append(f"field '{self.field}'")
        parts.append(self.message)
        return ": ".join(parts)
