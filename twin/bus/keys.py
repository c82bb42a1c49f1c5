"""Key expressions of the data path (docs/architecture.md).

The tower side publishes under ``multi/<tower>/<car>/...``; the twin publishes what it
predicts under ``twin/<tower>/<car>/...``. One twin process follows every car matched by
a key expression such as ``multi/rottweil/*``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

from twin.bus.wire import CAR_FRAME_STREAM
from twin.errors import InputError

TOWER_ROOT = "multi"
# the key of each stream a car's gateway may send (twin.bus.wire.STREAM_KIND), as its
# path under the car's base
SENSOR_PATHS = {"cabin": "imu/cabin", "sledge": "imu/sledge",
                "actuator1": "actuator/1/state", "actuator2": "actuator/2/state",
                "travel": "travel", CAR_FRAME_STREAM: "frame"}
TWIN_ROOT = "twin"
OUTPUT_PATH = "output/imu/cabin"  # a car's twin output, under twin/<tower>/<car>/
# a twin worker's liveliness token and health: twin/@workers/<id>[/health]. A chunk that
# starts with "@" is verbatim in zenoh: no wildcard matches it, so neither twin/*/*/health
# nor twin/** (a car's consumers, a recorder) sees the workers' keys
WORKERS_ROOT = f"{TWIN_ROOT}/@workers"
# the parameter set in force, announced by the server to every worker (twin.live.params_bus)
PARAMS_KEY = f"{TWIN_ROOT}/@params"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


def _check(name: str, what: str) -> str:
    if not _NAME.match(name):
        raise InputError(f"{what} {name!r}: use letters, digits, '_' or '-'")
    return name


@dataclass(frozen=True)
class CarKeys:
    """All keys of one car."""

    tower: str
    car: str

    def __post_init__(self):
        _check(self.tower, "tower name")
        _check(self.car, "car name")

    @cached_property
    def base(self) -> str:  # cached: the live twin asks for it several times per batch
        return f"{TOWER_ROOT}/{self.tower}/{self.car}"

    @property
    def twin_base(self) -> str:
        return f"{TWIN_ROOT}/{self.tower}/{self.car}"

    @property
    def name(self) -> str:
        """``tower/car``: the car's name in the API, the dashboard and the logs."""
        return f"{self.tower}/{self.car}"

    @classmethod
    def parse(cls, text: str) -> CarKeys:
        """A car from its name ``tower/car`` or a key base (``multi/tower/car``,
        ``twin/tower/car``); an :class:`~twin.errors.InputError` says what is wrong. A
        leading ``multi`` or ``twin`` is always a key's root, never a tower."""
        parts = text.split("/")
        if parts[0] in (TOWER_ROOT, TWIN_ROOT):
            parts = parts[1:]
        if len(parts) != 2:
            raise InputError(f"car {text[:60]!r}: a car is 'tower/car'")
        return cls(*parts)

    def sensor(self, stream: str) -> str:
        """The key of sensor stream ``stream`` (:data:`SENSOR_PATHS`)."""
        return f"{self.base}/{SENSOR_PATHS[stream]}"

    def imu(self, where: str) -> str:
        if where not in ("cabin", "sledge"):
            raise InputError(f"IMU {where!r}: 'cabin' or 'sledge'")
        return f"{self.base}/imu/{where}"

    def actuator_state(self, i: int) -> str:
        return f"{self.base}/actuator/{_actuator(i)}/state"

    def actuator_command(self, i: int) -> str:
        return f"{self.base}/actuator/{_actuator(i)}/command"

    @property
    def travel(self) -> str:
        return f"{self.base}/travel"

    @property
    def frame(self) -> str:
        """Every sensor stream of the car in one batch a block (``car_frame``,
        :data:`twin.bus.wire.CAR_FRAME`): what a car's gateway publishes instead of the
        five streams."""
        return f"{self.base}/frame"

    @property
    def abort(self) -> str:
        return f"{self.base}/abort"

    @property
    def output(self) -> str:
        """The twin's prediction of the cabin IMU and its residual, one batch a block
        (:data:`twin.bus.wire.TWIN_OUTPUT`)."""
        return f"{self.twin_base}/{OUTPUT_PATH}"

    @property
    def health(self) -> str:
        return f"{self.twin_base}/health"


def worker_token(worker_id: str) -> str:
    """The liveliness token of twin worker ``worker_id``."""
    return f"{WORKERS_ROOT}/{_check(worker_id, 'worker id')}"


def worker_health(worker_id: str) -> str:
    return f"{worker_token(worker_id)}/health"


def _actuator(i: int) -> int:
    if i not in (1, 2):
        raise InputError(f"actuator {i!r}: 1 or 2")
    return i


def parse_sensor_key(key: str) -> tuple[CarKeys, str] | None:
    """``multi/<tower>/<car>/<stream...>`` -> (CarKeys, stream) or None."""
    parts = key.split("/", 3)
    if len(parts) < 4:
        return None
    car = parse_car_base("/".join(parts[:3]))
    return None if car is None else (car, parts[3])


def parse_car_base(base: str) -> CarKeys | None:
    """``multi/<tower>/<car>`` (a car's key base, the key of its liveliness token) ->
    CarKeys, or None."""
    parts = base.split("/")
    if len(parts) != 3 or parts[0] != TOWER_ROOT:
        return None
    try:
        return CarKeys(parts[1], parts[2])
    except InputError:
        return None
