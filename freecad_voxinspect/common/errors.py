"""One error family for everything a user can act on; the CLI prints these without a traceback."""

from __future__ import annotations


class VoxInspectError(Exception):
    """Base of every error whose message is meant for the user (names the file, line or field)."""


class InputError(VoxInspectError):
    """A file or argument given by the user is unreadable, malformed or meaningless."""

    def __init__(self, message: str, path: object = None, line: int | None = None, field: str | None = None):
        where = []
        if path is not None:
            where.append(str(path))
        if line is not None:
            where.append(f"line {line}")
        if field is not None:
            where.append(f"field '{field}'")
        super().__init__(f"{': '.join([', '.join(where), message]) if where else message}")
        self.path, self.line, self.field = path, line, field


class SegmentationError(VoxInspectError):
    """The cloud cannot be segmented (e.g. too few points, degenerate geometry)."""


class InspectionError(VoxInspectError):
    """Alignment, matching or measurement cannot produce a trustworthy result."""
