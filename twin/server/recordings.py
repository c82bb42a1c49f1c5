"""The server's recordings: files on disk, uploads checked before they are kept, and one
recorder on the bus at a time.

An upload is written to a hidden temporary file, refused whole when it exceeds the size
limit (:class:`UploadTooLargeError`, HTTP 413) or cannot be read as the format it claims
(:class:`~twin.errors.InputError`, 422), and only then renamed into place; an existing
recording is never overwritten, so nothing stored is lost to a bad upload.

Every name that enters the server (a stored recording's, an upload's, a comfort
upload's) passes :func:`check_name`, and every file read for its samples passes
:func:`check_signals` (a sampling rate inside ``[uploads]`` min/max_sampling_rate_hz,
at most max_duration_s long), with the limits of ``config/server.toml`` ``[uploads]``.
Errors name a file by the name its sender gave, never by the server's temporary path
(:func:`user_error`).
"""

from __future__ import annotations

import math
import re
import secrets
import threading
import time
import unicodedata
from pathlib import Path

from twin.errors import InputError
from twin.server.timestamps import utc_iso
from twin.tomlconfig import Integer, Number, section_table

MCAP_MAGIC = b"\x89MCAP0\r\n"
STORED_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")  # what the store keeps
# Unicode categories refused in any name: control (NUL, newline, DEL, C1), format
# (bidirectional overrides that hide a name's real end), surrogates (bytes that were not
# UTF-8), line and paragraph separators
BAD_CATEGORIES = ("Cc", "Cf", "Cs", "Zl", "Zp")
SEPARATORS = ("/", "\\")
UPLOAD_LIMIT_KEYS = {"max_name_chars": Integer(), "max_name_bytes": Integer(),
                     "min_sampling_rate_hz": Number(), "max_sampling_rate_hz": Number(),
                     "max_duration_s": Number()}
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


def check_upload_limits(table: dict, where: str) -> dict:
    """The ``[uploads]`` section: every key of :data:`UPLOAD_LIMIT_KEYS`, > 0, and a
    sampling-rate band with min < max."""
    table = section_table({"uploads": table}, "uploads", UPLOAD_LIMIT_KEYS, where)
    out = {k: kind.check(table[k], f"{where}: key 'uploads.{k}'")
           for k, kind in UPLOAD_LIMIT_KEYS.items()}
    if not out["min_sampling_rate_hz"] < out["max_sampling_rate_hz"] < math.inf:
        raise InputError(f"{where}: min_sampling_rate_hz {out['min_sampling_rate_hz']:g} "
                         f"must be below max_sampling_rate_hz "
                         f"{out['max_sampling_rate_hz']:g} (finite)")
    return out


def default_limits() -> dict:
    """``[uploads]`` of the project's config/server.toml (a server passes its own)."""
    from twin.params import config_dir
    from twin.tomlconfig import read_toml
    path = config_dir() / "server.toml"
    return check_upload_limits(read_toml(path).get("uploads", {}), f"{path}: [uploads]")


def shown_name(name) -> str:
    """A name as an error message may repeat it: repr, at most 80 characters."""
    text = repr(name)
    return text if len(text) <= 80 else text[:60] + "...'"


def check_name(name, limits: dict, what: str = "recording name", stored: bool = True) -> str:
    """The one check of a name that enters the server; the name, or an InputError.

    Any name: a non-empty string of at most ``max_name_chars`` characters and
    ``max_name_bytes`` bytes in UTF-8, no control, format or separator characters
    (:data:`BAD_CATEGORIES`: NUL, newlines, ...), no path separator, not '.' or '..'.
    A ``stored`` name (a file the store keeps) also: letters, digits, '.', '_' and '-',
    starting with a letter or digit, and a suffix of :data:`SUFFIXES`.
    """
    if not isinstance(name, str) or not name:
        raise InputError(f"{what}: missing (a file name is needed)")
    shown = shown_name(name)
    if len(name) > limits["max_name_chars"]:
        raise InputError(f"{what} {shown}: {len(name)} characters, at most "
                         f"{limits['max_name_chars']} ([uploads] max_name_chars)")
    bad = next((c for c in name if unicodedata.category(c) in BAD_CATEGORIES), None)
    if bad is not None:
        raise InputError(f"{what} {shown}: contains U+{ord(bad):04X} (a control or "
                         f"format character) at {name.index(bad)}")
    size = len(name.encode("utf-8"))
    if size > limits["max_name_bytes"]:
        raise InputError(f"{what} {shown}: {size} bytes in UTF-8, at most "
                         f"{limits['max_name_bytes']} ([uploads] max_name_bytes)")
    if any(sep in name for sep in SEPARATORS) or name in (".", ".."):
        raise InputError(f"{what} {shown}: a plain file name, no path")
    if not stored:
        return name
    if not STORED_NAME_RE.match(name) or ".." in name:
        raise InputError(f"{what} {shown}: use letters, digits, '.', '_' and '-' "
                         f"(at most {limits['max_name_chars']}, no path)")
    if Path(name).suffix.lower() not in SUFFIXES:
        raise InputError(f"{what} {shown}: the suffix must be one of "
                         f"{', '.join(SUFFIXES)}")
    return name


def user_error(exc: InputError, path: Path, name: str) -> InputError:
    """The error with the server's path of a file replaced by the name its sender gave."""
    return InputError(str(exc).replace(str(path), name))


def check_rate(fs_hz: float, limits: dict, where: str) -> None:
    """A sampling rate inside ``[uploads]`` min/max_sampling_rate_hz, or an InputError."""
    lo, hi = limits["min_sampling_rate_hz"], limits["max_sampling_rate_hz"]
    if not (math.isfinite(fs_hz) and lo <= fs_hz <= hi):
        raise InputError(f"{where}: sampling rate {fs_hz:g} Hz is outside {lo:g} .. {hi:g} "
                         f"Hz ([uploads] min/max_sampling_rate_hz)")


def check_signals(signals, limits: dict, name: str) -> None:
    """Cabin signals of a file: a physical sampling rate and at most max_duration_s."""
    check_rate(signals.fs_hz, limits, name)
    if signals.duration_s > limits["max_duration_s"]:
        raise InputError(f"{name}: {signals.duration_s:.6g} s of samples, at most "
                         f"{limits['max_duration_s']:g} s ([uploads] max_duration_s)")


def check_mcap_batches(rec, limits: dict, name: str) -> None:
    """Every batch of an MCAP recording: its sample interval a rate inside the band, and
    the recording at most max_duration_s long (sensor time)."""
    from twin.bus import wire
    first: dict[str, int] = {}
    for m in rec.messages:
        try:
            batch = m.batch  # (the reader gives v2 batches decoded; v1 bytes decode here)
        except wire.WireError:
            continue  # not a batch: its reader says what is wrong with it
        if batch is None:
            continue  # the twin's health
        t0_ns, dt_ns = batch.t0_ns, batch.dt_ns
        if dt_ns <= 0:
            raise InputError(f"{name}: {m.key}: sample interval {dt_ns} ns")
        check_rate(1e9 / dt_ns, limits, f"{name}: {m.key}")
        start = first.setdefault(m.key, t0_ns)
        if (t0_ns - start) * 1e-9 > limits["max_duration_s"]:
            raise InputError(f"{name}: {m.key}: {(t0_ns - start) * 1e-9:.6g} s of samples, "
                             f"at most {limits['max_duration_s']:g} s ([uploads] "
                             f"max_duration_s)")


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


def validate_file(path: Path, name: str, limits: dict) -> dict:
    """Read the whole file as its format and check its samples (:func:`check_signals`,
    :func:`check_mcap_batches`); an InputError says where it is broken, naming the file
    ``name`` (never ``path``)."""
    try:
        fmt = sniff_format(path)
        if fmt == "mcap":
            from twin.record import mcap_io
            rec = mcap_io.read_recording(path)
            if not rec.channels:
                raise InputError(f"{name}: an MCAP file with no channels")
            check_mcap_batches(rec, limits, name)
            times = [m.log_time_ns for m in rec.messages] if rec.messages else [0]
            return {"format": fmt, "duration_s": (max(times) - min(times)) * 1e-9}
        from twin.comfort.config import load_config
        from twin.comfort.sources import read_cabin
        signals = read_cabin(path, load_config()["input"], fmt)
        check_signals(signals, limits, name)
        return {"format": fmt, "duration_s": signals.duration_s}
    except InputError as exc:
        raise user_error(exc, path, name) from None


class RecordingStore:
    """``<data_dir>/recordings``: list, keep, give back and delete files; record the bus."""

    def __init__(self, directory: str | Path, max_upload_bytes: int,
                 limits: dict | None = None):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.max_upload_bytes = max_upload_bytes
        # [uploads] of the server's config (create_app sets it; default: the project's)
        self.limits = limits if limits is not None else default_limits()
        self.lock = threading.Lock()
        self.active = None  # (name, Recorder, writer, started monotonic)
        # () -> (parameter set, scenario name or None) of a bus recording (build_state)
        self.context = None
        self.info: dict[str, dict] = {}

    def path(self, name: str) -> Path:
        path = self.dir / check_name(name, self.limits)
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
        check_name(name, self.limits)
        final = self.dir / name
        if final.exists() or (self.active and self.active[0] == name):
            raise StoreConflictError(f"a recording named {name!r} exists: delete it first or "
                           f"choose another name")
        # hidden (the list skips dot files), and not made of the sender's name
        tmp = self.dir / f".upload-{secrets.token_hex(8)}"
        try:
            size = write_limited(chunks, tmp, self.max_upload_bytes, name)
            if size == 0:
                raise InputError(f"{name}: empty file")
            info = validate_file(tmp, name, self.limits)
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
        name = check_name(name or time.strftime("rec-%Y%m%d-%H%M%S.mcap", time.gmtime()),
                          self.limits)
        if not name.endswith(".mcap"):
            raise InputError(f"recording name {name!r}: a bus recording is an .mcap file")
        with self.lock:
            if self.active is not None:
                raise StoreConflictError(f"already recording {self.active[0]}: stop it first")
            if (self.dir / name).exists():
                raise StoreConflictError(f"a recording named {name!r} exists")
            info = {"recorder": "twin serve", "keys": " ".join(keys),
                    "started_utc": utc_iso()}
            attachments = []
            if self.context is not None:
                from twin.record.context import run_attachments
                params, scenario = self.context()
                attachments = run_attachments(params, scenario)
                info.update(params_source=params.source, scenario=scenario or "")
            writer = mcap_io.RecordingWriter(self.dir / name, info=info,
                                             attachments=attachments)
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
