"""Test-only fault injection: makes a car's twin fail on purpose, so the server's
supervision can be tested against a real process without a parameter set that passes
every check and still breaks the model (there should be none).

Inert unless the environment variable ``TWIN_FAULT_INJECT`` is set when the process
starts, as ``car_step:<path>``. Then stepping a car's twin raises :class:`InjectedFaultError`
while the file ``<path>`` exists and one of its lines names the car (``tower/car``, or
``*`` for every car). Nothing else reads the variable; never set it in production.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "TWIN_FAULT_INJECT"
POINTS = ("car_step",)


class InjectedFaultError(RuntimeError):
    """The fault asked for by ``TWIN_FAULT_INJECT`` (tests only)."""


def _parse(spec: str | None) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for part in (spec or "").split(","):
        point, sep, path = part.strip().partition(":")
        if sep and point in POINTS and path:
            out[point] = Path(path)
    return out


_ARMED = _parse(os.environ.get(ENV))


def check(point: str, car: str) -> None:
    """Raise :class:`InjectedFaultError` if the fault ``point`` is armed for ``car`` (the key
    base ``multi/tower/car`` or ``tower/car``); a no-op without ``TWIN_FAULT_INJECT``."""
    if not _ARMED:
        return
    path = _ARMED.get(point)
    if path is None:
        return
    try:
        names = {line.strip() for line in path.read_text().splitlines()}
    except OSError:  # no trigger file: no fault
        return
    if "*" in names or car.removeprefix("multi/") in names:
        raise InjectedFaultError(f"fault injected at {point} ({ENV}, {path})")
