"""Parameter versions: every set the twin has used, kept on disk, one of them in force.

A new version comes from an edit (``PUT /api/params``) or an adopted identification
result. A set is validated (:func:`twin.params.validate`) before it becomes a version, so
a refused set leaves the one in force untouched. Versions are JSON files under
``<data_dir>/params/`` (the nested tree of the TOML file plus when, why and what
changed), so they outlive the server; ``active.json`` names the one in force, so a
restart on the same data directory keeps it (unless the server is started with a set of
its own, ``--params``). Every file is written atomically (:mod:`twin.server.persist`); a
version file that cannot be read is logged and skipped.
"""

from __future__ import annotations

import json
import logging
import re
import threading
from dataclasses import dataclass
from pathlib import Path

from twin import params as params_mod
from twin.errors import InputError
from twin.server.persist import read_json, remove_stale_temps, write_json
from twin.server.timestamps import utc_iso

log = logging.getLogger("twin.server")
VERSION_FILE = re.compile(r"^v(\d+)\.json$")


@dataclass
class Version:
    number: int
    params: params_mod.Params
    created_utc: str
    note: str
    changed: list[str]

    def summary(self, active: bool) -> dict:
        return {"version": self.number, "created_utc": self.created_utc, "note": self.note,
                "changed": self.changed, "active": active}

    def to_dict(self) -> dict:
        return {"version": self.number, "created_utc": self.created_utc, "note": self.note,
                "changed": self.changed, "source": self.params.source,
                "values": self.params.describe()}


def _quiet_validate(tree: dict, where: str) -> params_mod.Params:
    return params_mod.from_tree(tree, where)


class ParamsStore:
    """The versions of one server, and the one in force.

    ``keep_active``: the version ``active.json`` names stays in force, and ``initial``
    only starts an empty store (a server started on the default set); otherwise (a set
    asked for, ``--params``) ``initial`` comes into force, as a new version unless one
    holds the same values.
    """

    def __init__(self, directory: str | Path, initial: params_mod.Params,
                 keep_active: bool = False):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(self.dir)
        self.lock = threading.Lock()
        self.listeners: list = []
        self.versions: dict[int, Version] = {}
        self._highest = 0  # of every version file, read or not: a number is never reused
        for path in sorted(self.dir.glob("v*.json")):
            m = VERSION_FILE.match(path.name)
            if m is None:
                continue
            self._highest = max(self._highest, int(m.group(1)))
            try:
                v = self._read(path)
            except InputError as exc:
                log.warning("%s: skipped", exc)
                continue
            self.versions[v.number] = v
        stored = self._read_active()
        if keep_active and stored is not None:
            self.active = stored
            log.info("parameter version %d in force (as before the restart)", stored)
            return
        same = [n for n, v in self.versions.items() if v.params.values == initial.values]
        if same:
            self._set_active(max(same))
        else:
            self._add(initial, f"loaded from {initial.source}", [])

    # ---- reading ----------------------------------------------------------------------
    @property
    def latest(self) -> Version:
        return self.versions[max(self.versions)]

    @property
    def current(self) -> Version:
        return self.versions[self.active]

    @property
    def params(self) -> params_mod.Params:
        return self.current.params

    def get(self, number: int) -> Version:
        if number not in self.versions:
            raise KeyError(number)
        return self.versions[number]

    def list(self) -> list[dict]:
        return [v.summary(v.number == self.active) for v in self.versions.values()]

    # ---- changing ---------------------------------------------------------------------
    def update(self, values: dict, note: str) -> Version:
        """A new version: ``values`` (flat keys) over the set in force; refused
        (InputError, nothing changes) when the result is not a valid set or not an
        admissible one (:func:`twin.params.check_admissible`)."""
        if not isinstance(values, dict) or not values:
            raise InputError("values: give at least one parameter key with its new value")
        base = self.params
        unknown = [k for k in values if k not in base.values]
        if unknown:
            raise InputError(f"values: unknown parameter key(s) {', '.join(unknown)} "
                             f"(GET /api/params lists them)")
        new = base.replace(**values)
        params_mod.check_admissible(new, "values")  # bounds, equilibrium, modes: 422
        changed = [k for k in values if base.values[k] != new.values[k]]
        with self.lock:
            version = self._add(new, note or "edited", changed)
        self._notify()
        return version

    def activate(self, number: int) -> Version:
        """Put an earlier version in force, if it is admissible by today's checks (one
        stored before them may not be): else InputError (422), the set in force kept."""
        version = self.get(number)
        params_mod.check_admissible(version.params, f"version {number}")
        with self.lock:
            self._set_active(number)
        self._notify()
        return version

    def on_change(self, listener) -> None:
        """Call ``listener(params)`` whenever another set comes into force."""
        self.listeners.append(listener)

    # ---- files ------------------------------------------------------------------------
    def _add(self, params: params_mod.Params, note: str, changed: list[str]) -> Version:
        number = max(max(self.versions, default=0), self._highest) + 1
        version = Version(number, params_mod.Params(params.values, f"version {number}"),
                          utc_iso(), note, changed)
        doc = {"version": number, "created_utc": version.created_utc, "note": note,
               "changed": changed, "tree": params.to_tree()}
        write_json(self.dir / f"v{number:04d}.json", doc)
        self._highest = number
        self.versions[number] = version
        self._set_active(number)
        return version

    def _set_active(self, number: int) -> None:
        """``number`` in force, and so after a restart (written before it counts)."""
        write_json(self.dir / "active.json", {"version": number})
        self.active = number

    def _read(self, path: Path) -> Version:
        try:
            doc = json.loads(path.read_text())
            number = int(doc["version"])
            params = _quiet_validate(doc["tree"], f"version {number}")
            return Version(number, params, doc["created_utc"], doc["note"], doc["changed"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path}: not a parameter version file ({exc})") from None

    def _read_active(self) -> int | None:
        """The version ``active.json`` names, if it is one of the versions read."""
        doc = read_json(self.dir / "active.json", "the active parameter version")
        if doc is None:
            return None
        try:
            number = int(doc["version"])
        except (ValueError, KeyError, TypeError):
            log.warning("%s: not a version number (%r): skipped", self.dir / "active.json",
                        doc)
            return None
        if number not in self.versions:
            log.warning("%s: version %d is not stored (or not readable): skipped",
                        self.dir / "active.json", number)
            return None
        return number

    def _notify(self) -> None:
        for listener in self.listeners:
            listener(self.params)
