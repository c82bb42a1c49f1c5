"""Finished identification runs kept on disk, so a restarted server still answers
``GET /api/ident/runs/{id}`` for them and can adopt their fit.

One JSON file per run, ``<dir>/<id>.json``: the run object as the API gives it
(:meth:`twin.server.ident_runs.Run.to_dict`, with the result) and the values an adoption
puts into force. Written atomically once the run has ended and again when it is adopted
(:mod:`twin.server.persist`); a file that cannot be read back is logged and skipped.
"""

from __future__ import annotations

import contextlib
import logging
import re
from pathlib import Path

from twin.server.persist import read_json, remove_stale_temps, write_json

log = logging.getLogger("twin.server")

SCHEMA = "multi-twin.server.ident-run.v1"
RUN_ID = re.compile(r"^r(\d+)$")


class RunStore:
    """The finished runs of one data directory."""

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(self.dir)

    def save(self, run) -> None:
        """Keep a finished :class:`~twin.server.ident_runs.Run` (a failure to write is
        logged: the run stays in memory)."""
        try:
            write_json(self.dir / f"{run.id}.json", {"schema": SCHEMA, "run": run.to_dict(),
                                                    "adoptable": run.adoptable})
        except (OSError, TypeError, ValueError) as exc:
            log.error("identification run %s: not kept on disk (%s)", run.id, exc)

    def delete(self, run_id: str) -> None:
        with contextlib.suppress(OSError):
            (self.dir / f"{run_id}.json").unlink()

    def load(self) -> list:
        """The runs kept, as :class:`~twin.server.ident_runs.Run` objects, oldest first."""
        runs = []
        for path in self.dir.glob("r*.json"):
            m = RUN_ID.match(path.stem)
            if m is None:
                continue
            doc = read_json(path, "a finished identification run")
            if doc is None:
                continue
            try:
                run = restore(doc)
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                log.warning("%s: not an identification run (%s: %s): skipped", path,
                            type(exc).__name__, exc)
                continue
            if run.id != path.stem:
                log.warning("%s: holds run %s: skipped", path, run.id)
                continue
            runs.append(run)
        return sorted(runs, key=lambda r: int(RUN_ID.match(r.id).group(1)))

    @staticmethod
    def next_number(runs) -> int:
        """The number of the next run id after ``runs`` (ids are never reused)."""
        return 1 + max((int(RUN_ID.match(r.id).group(1)) for r in runs), default=0)


def restore(doc: dict):
    """A finished :class:`~twin.server.ident_runs.Run` from a stored document."""
    from twin.server.ident_request import RunSpec
    from twin.server.ident_runs import FINAL, Run
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ValueError(f"schema is not {SCHEMA!r}")
    r, q = doc["run"], doc["run"]["request"]
    if r["status"] not in FINAL:
        raise ValueError(f"status {r['status']!r} is not a final one")
    if not RUN_ID.match(str(r["id"])):
        raise ValueError(f"id {r['id']!r}")
    actuator = str(q["actuator"])
    actuators = (1, 2) if actuator == "both" else (int(actuator),)
    request = RunSpec(q["source"], q["car"], actuators, actuator,
                         tuple(float(f) for f in q["frequencies_hz"]),
                         float(q["amplitude_N"]), q.get("recording"))
    adoptable = doc.get("adoptable")
    if adoptable is not None and not isinstance(adoptable, dict):
        raise ValueError("adoptable is not an object")
    return Run(id=r["id"], request=request, status=r["status"],
               progress=dict(r["progress"]), created_utc=r["created_utc"],
               started_utc=r["started_utc"], finished_utc=r["finished_utc"],
               error=r["error"], result=r["result"], info=dict(r["info"]),
               warnings=list(r["warnings"]), adoptable=adoptable)
