"""Parameter versions: every set the twin has used, kept on disk, one of them in force.

A new version comes from an edit (``PUT /api/params``) or an adopted identification
result. A set is validated (:func:`twin.params.validate`) before it becomes a version, so
a refused set leaves the one in force untouched. Versions are JSON files under
``<data_dir>/params/`` (the nested tree of the TOML file plus when, why and what
changed), so they outlive the server.
"""

from __future__ import annotations

import json
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

from twin import params as params_mod
from twin.errors import InputError
from twin.server.timestamps import utc_iso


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
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Table 1's I_eu rounding, reported by `twin params`
        return params_mod.from_tree(tree, where)


class ParamsStore:
    """The versions of one server, and the one in force."""

    def __init__(self, directory: str | Path, initial: params_mod.Params):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.lock = threading.Lock()
        self.listeners: list = []
        self.versions: dict[int, Version] = {}
        for path in sorted(self.dir.glob("v*.json")):
            v = self._read(path)
            self.versions[v.number] = v
        if not self.versions or self.latest.params.values != initial.values:
            self._add(initial, f"loaded from {initial.source}", [])
        self.active = self._read_active()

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
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            new = base.replace(**values)
        params_mod.check_admissible(new, "values")  # bounds, equilibrium, modes: 422
        changed = [k for k in values if base.values[k] != new.values[k]]
        with self.lock:
            version = self._add(new, note or "edited", changed)
        self._notify()
        return version

    def activate(self, number: int) -> Version:
        version = self.get(number)
        with self.lock:
            self.active = number
            (self.dir / "active.json").write_text(json.dumps({"version": number}))
        self._notify()
        return version

    def on_change(self, listener) -> None:
        """Call ``listener(params)`` whenever another set comes into force."""
        self.listeners.append(listener)

    # ---- files ------------------------------------------------------------------------
    def _add(self, params: params_mod.Params, note: str, changed: list[str]) -> Version:
        number = max(self.versions, default=0) + 1
        version = Version(number, params_mod.Params(params.values, f"version {number}"),
                          utc_iso(), note, changed)
        doc = {"version": number, "created_utc": version.created_utc, "note": note,
               "changed": changed, "tree": params.to_tree()}
        tmp = self.dir / f".v{number:04d}.json.tmp"
        tmp.write_text(json.dumps(doc, indent=1))
        tmp.replace(self.dir / f"v{number:04d}.json")
        self.versions[number] = version
        self.active = number
        (self.dir / "active.json").write_text(json.dumps({"version": number}))
        return version

    def _read(self, path: Path) -> Version:
        try:
            doc = json.loads(path.read_text())
            number = int(doc["version"])
            params = _quiet_validate(doc["tree"], f"version {number}")
            return Version(number, params, doc["created_utc"], doc["note"], doc["changed"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path}: not a parameter version file ({exc})") from None

    def _read_active(self) -> int:
        try:
            number = int(json.loads((self.dir / "active.json").read_text())["version"])
        except (OSError, ValueError, KeyError, TypeError):
            return self.latest.number
        return number if number in self.versions else self.latest.number

    def _notify(self) -> None:
        for listener in self.listeners:
            listener(self.params)
