"""The server's recordings: files on disk, uploads checked before they are kept, and one
recorder on the bus at a time.

An upload is written to a hidden temporary file, refused whole when it exceeds the size
limit (:class:`UploadTooLargeError`, HTTP 413) or cannot be read as the format it claims
(:class:`~twin.errors.InputError`, 422), and only then renamed into place; an existing
recording is never overwritten, so nothing stored is lost to a bad upload.
"""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

from twin.errors import InputError
from twin.server.timestamps import utc_iso

MCAP_MAGIC = b"\x89MCAP0\r\n"
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
SUFFIXES = {".mcap": "mcap", ".csv": "csv", ".txt": "csv"}
CHUNK = 1 << 20


class UploadTooLargeError(Exception):
    """An upload beyond the configured size."""


class StoreConflictError(Exception):
    """The request does not fit the store's state (a name taken, no recorder running)."""


def write_limited(chunks, path: Path, limit: int, name: str) -> int:
    """Write an iterator of byte chunks to ``path``; its size, or UploadTooLargeError
    once it passes ``limit`` bytes."""
    size = 0
    with open(path, "wb") as fh:
        for chunk in chunks:
            size += len(chunk)
            if size > limit:
                raise UploadTooLargeError(f"{name}: more than {limit} bytes (config [http] "
                                          f"max_upload_bytes)")
            fh.write(chunk)
    return size


def file_chunks(fh):
    """The chunks of an open binary file (an upload's spooled file)."""
    return iter(lambda: fh.read(CHUNK), b"")


def check_name(name: str) -> str:
    if not NAME_RE.match(name or "") or ".." in name:
        raise InputError(f"recording name {name!r}: use letters, digits, '.', '_' and '-' "
                         f"(at most 128, no path)")
    if Path(name).suffix.lower() not in SUFFIXES:
        raise InputError(f"recording name {name!r}: the suffix must be one of "
                         f"{', '.join(SUFFIXES)}")
    return name


def sniff_format(path: Path) -> str:
    """'mcap', or the CSV flavour twin.comfort knows ('csv', 'evimp1', 'plain')."""
    with open(path, "rb") as fh:
        head = fh.read(len(MCAP_MAGIC))
    if head == MCAP_MAGIC:
        return "mcap"
    from twin.comfort.sources import detect_format
    return detect_format(path)


def describe_file(path: Path) -> dict:
    """Name, format, size, time and (when cheap to read) duration of a stored file."""
    entry = {"name": path.name, "size_bytes": path.stat().st_size,
             "created_utc": utc_iso(path.stat().st_mtime)}
    try:
        entry["format"] = sniff_format(path)
    except InputError:
        entry["format"] = "unknown"
    entry["duration_s"] = None
    return entry


def validate_file(path: Path, name: str) -> dict:
    """Read the whole file as its format; an InputError says where it is broken."""
    fmt = sniff_format(path)
    if fmt == "mcap":
        from twin.record import mcap_io
        rec = mcap_io.read_recording(path)
        if not rec.channels:
            raise InputError(f"{name}: an MCAP file with no channels")
        times = [m.log_time_ns for m in rec.messages] if rec.messages else [0]
        return {"format": fmt, "duration_s": (max(times) - min(times)) * 1e-9}
    from twin.comfort.config import load_config
    from twin.comfort.sources import read_cabin
    signals = read_cabin(path, load_config()["input"], fmt)
    return {"format": fmt, "duration_s": signals.duration_s}


class RecordingStore:
    """``<data_dir>/recordings``: list, keep, give back and delete files; record the bus."""

    def __init__(self, directory: str | Path, max_upload_bytes: int):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.max_upload_bytes = max_upload_bytes
        self.lock = threading.Lock()
        self.active = None  # (name, Recorder, writer, started monotonic)
        self.info: dict[str, dict] = {}

    def path(self, name: str) -> Path:
        path = self.dir / check_name(name)
        if not path.is_file():
            raise KeyError(name)
        return path

    def list(self) -> list[dict]:
        out = []
        for path in sorted(self.dir.iterdir()):
            if path.is_file() and not path.name.startswith(".") and \
                    path.suffix.lower() in SUFFIXES:
                entry = describe_file(path)
                entry.update(self.info.get(path.name, {}))
                out.append(entry)
        return out

    def save_upload(self, name: str, chunks) -> dict:
        """Keep an upload given as an iterator of byte chunks (see module docstring)."""
        check_name(name)
        final = self.dir / name
        if final.exists() or (self.active and self.active[0] == name):
            raise StoreConflictError(f"a recording named {name!r} exists: delete it first or "
                           f"choose another name")
        tmp = self.dir / f".upload-{threading.get_ident()}-{name}"
        try:
            size = write_limited(chunks, tmp, self.max_upload_bytes, name)
            if size == 0:
                raise InputError(f"{name}: empty file")
            info = validate_file(tmp, name)
            with self.lock:
                if final.exists():
                    raise StoreConflictError(f"a recording named {name!r} exists")
                tmp.replace(final)
        finally:
            tmp.unlink(missing_ok=True)
        self.info[name] = info
        entry = describe_file(final)
        entry.update(info)
        return entry

    def delete(self, name: str) -> None:
        if self.active and self.active[0] == name:
            raise StoreConflictError(f"{name} is being recorded: stop the recording first")
        self.path(name).unlink()
        self.info.pop(name, None)

    # ---- recording the bus ------------------------------------------------------------
    def start(self, session, name: str | None, keys: list[str]) -> dict:
        from twin.record import mcap_io
        from twin.record.recorder import Recorder, _check_keyexpr
        if session is None:
            raise StoreConflictError("the server has no bus session: nothing to record")
        for k in keys:
            _check_keyexpr(k)
        name = check_name(name or time.strftime("rec-%Y%m%d-%H%M%S.mcap", time.gmtime()))
        if not name.endswith(".mcap"):
            raise InputError(f"recording name {name!r}: a bus recording is an .mcap file")
        with self.lock:
            if self.active is not None:
                raise StoreConflictError(f"already recording {self.active[0]}: stop it first")
            if (self.dir / name).exists():
                raise StoreConflictError(f"a recording named {name!r} exists")
            writer = mcap_io.RecordingWriter(self.dir / name,
                                             info={"recorder": "twin serve",
                                                   "keys": " ".join(keys),
                                                   "started_utc": utc_iso()})
            self.active = (name, Recorder(session, keys, writer), writer, time.monotonic())
        return self.status()

    def status(self) -> dict:
        if self.active is None:
            return {"active": False}
        name, _, writer, started = self.active
        return {"active": True, "name": name, "messages": sum(writer.counts.values()),
                "elapsed_s": round(time.monotonic() - started, 3)}

    def stop(self) -> dict:
        with self.lock:
            if self.active is None:
                raise StoreConflictError("no recording is running")
            name, rec, writer, started = self.active
            self.active = None
        rec.stop()  # also finishes the file
        return {"name": name, "active": False, "duration_s": round(time.monotonic() - started, 3),
                "messages": dict(writer.counts), "total_messages": sum(writer.counts.values()),
                "dropped": rec.drops.as_dict(), "size_bytes": (self.dir / name).stat().st_size}
