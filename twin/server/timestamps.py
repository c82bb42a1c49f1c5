"""Times the server reports: ISO 8601 in UTC with a ``Z`` (``2026-12-12T21:58:53Z``)."""

from __future__ import annotations

from datetime import UTC, datetime


def utc_iso(epoch_s: float | None = None, timespec: str = "seconds") -> str:
    """Now (or ``epoch_s``) in UTC; ``timespec`` as for :meth:`datetime.isoformat`."""
    t = datetime.now(UTC) if epoch_s is None else datetime.fromtimestamp(epoch_s, UTC)
    return t.isoformat(timespec=timespec).replace("+00:00", "Z")
