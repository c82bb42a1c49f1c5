"""The server's state files under its data directory: written atomically, read forgivingly.

A file is written to a temporary file in the same directory, flushed to disk, then put
in place with :func:`os.replace`, so a server killed mid-write leaves the old file (or
none), never half of one. A file that cannot be read back (corrupt, truncated by a full
disk, edited by hand) is logged and skipped: the server starts without it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import tempfile
from pathlib import Path

log = logging.getLogger("twin.server")


def write_json(path: str | Path, doc) -> None:
    """Write ``doc`` as JSON to ``path`` atomically (temp file, fsync, os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(doc, separators=(",", ":"))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # the rename itself on disk (not on every system)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def read_json(path: str | Path, what: str):
    """The JSON document in ``path``; None (and a warning naming ``what``) if it is
    missing or cannot be read. Never raises for a bad file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except OSError as exc:
        log.warning("%s: %s cannot be read (%s): skipped", path, what, exc.strerror)
        return None
    try:
        return json.loads(text)
    except ValueError as exc:
        log.warning("%s: %s is not valid JSON (%s): skipped", path, what, exc)
        return None


def remove_stale_temps(directory: str | Path) -> None:
    """Temporary files left by a server killed while writing (never read)."""
    with contextlib.suppress(OSError):
        for tmp in Path(directory).glob(".*.tmp"):
            with contextlib.suppress(OSError):
                tmp.unlink()
