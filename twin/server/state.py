"""Everything one ``twin serve`` process holds, built once and handed to the routes."""

from __future__ import annotations

import logging
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path

from twin import params as params_mod
from twin.bus.keys import CarKeys
from twin.server.live_hub import LiveHub
from twin.server.params_store import ParamsStore
from twin.server.recordings import RecordingStore

log = logging.getLogger("twin.server")

DEFAULT_RECORD_KEYS = ["multi/**", "twin/*/*/output/**", "twin/*/*/health"]


@dataclass
class ServerState:
    """The parts the routes use; ``session`` and ``live`` are None without a bus."""

    config: dict
    token: str
    data_dir: Path
    params: ParamsStore
    hub: LiveHub
    recordings: RecordingStore
    session: object = None
    live: object = None  # twin.live.runner.LiveTwin
    worker: object = None  # twin.live.worker.Worker whose twin ``live`` is (or None)
    fleet: object = None  # twin.live.fleet.FleetWatch: the cars other workers follow
    params_announcer: object = None  # twin.live.params_bus.ParamsAnnouncer: the set on the bus
    remote_outputs: object = None  # twin.server.remote_outputs.RemoteOutputs: others' cars
    ident: object = None  # twin.server.ident_runs.IdentRunManager
    scene: object = None  # twin.server.scene.CarScene
    viser_url: str | None = None
    emulator: object = None  # twin.server.serve.EmulatorSupervisor (None: not embedded)
    bus_wanted: bool = False  # the server should have a zenoh session (not --no-bus)
    scene_car: str | None = None  # tower/car shown in the 3D view (None: the first seen)
    deflection_scale: float = 1.0
    scene_recording: str | None = None  # the recording the 3D view plays back
    started_s: float = field(default_factory=time.monotonic)

    @property
    def uptime_s(self) -> float:
        return time.monotonic() - self.started_s

    @property
    def emulator_status(self) -> str | None:
        """None: not embedded; "running", "restarting ...", "stopped"."""
        return None if self.emulator is None else self.emulator.describe()

    @property
    def state_dir(self) -> Path:
        """Where what must survive a restart is kept (the last gap result, the runs)."""
        return self.data_dir / "state"

    def health(self) -> dict:
        """``status`` ok or degraded, with ``reasons``: each part that is down (no bus
        session, or one linked to nobody; the embedded emulator dead, restarting, or
        restarted and no data from it yet; a car whose twin failed, or whose data stopped
        ``[supervision] car_stale_s`` ago)."""
        reasons = []
        stale_limit_s = self.config["supervision"]["car_stale_s"]
        if self.bus_wanted and self.session is None:
            reasons.append("bus: no zenoh session")
        elif self.session is not None:
            bus = bus_problem(self.session)
            if bus:
                reasons.append(f"bus: {bus}")
        cars = self.live.status() if self.live is not None else {}
        em = self.emulator
        if em is not None and not em.up:
            reasons.append(f"emulator: {em.describe()}")
        elif em is not None and em.restarts:
            ran_s = em.running_s
            if any(c["stale_s"] > ran_s for c in cars.values()):
                reasons.append(f"emulator: restarted {ran_s:.1f} s ago, no data from it "
                               "yet")
        failed = {base: c["reason"] for base, c in cars.items() if c["status"] == "failed"}
        for base, c in cars.items():
            name = CarKeys.parse(base).name
            if base in failed:
                reasons.append(f"car {name}: failed ({c['reason']})")
            elif c["stale_s"] > stale_limit_s:
                reasons.append(f"car {name}: no data for {c['stale_s']:.0f} s")
        return {"status": "degraded" if reasons else "ok", "reasons": reasons,
                "cars_failed": sorted(CarKeys.parse(b).name for b in failed)}


def bus_problem(session) -> str | None:
    """What is wrong with the zenoh session, or None: closed, or linked to no peer and
    no router (the hub is gone: nothing reaches the twin)."""
    try:
        if session.is_closed():
            return "the zenoh session is closed"
        if not any(True for _ in session.info.peers_zid()) \
                and not any(True for _ in session.info.routers_zid()):
            return "connected to no peer or router (the hub is down or unreachable)"
    except Exception as exc:  # a session in trouble: say so rather than fail the health
        return f"the zenoh session cannot be queried ({type(exc).__name__}: {exc})"
    return None


def resolve_token(configured: str, environment: str | None) -> tuple[str, bool]:
    """The API token and whether it was made up now (then the server prints it)."""
    if configured:
        return configured, False
    if environment:
        return environment, False
    return secrets.token_urlsafe(18), True


def build_state(config: dict, token: str, data_dir: Path, initial: params_mod.Params,
                keep_active: bool = False) -> ServerState:
    """``keep_active``: the parameter version in force before a restart stays in force
    (``initial`` only starts an empty data directory)."""
    data_dir.mkdir(parents=True, exist_ok=True)
    state = ServerState(config=config, token=token, data_dir=data_dir,
                        params=ParamsStore(data_dir / "params", initial, keep_active),
                        hub=LiveHub(config["live"]["buffer_s"]),
                        recordings=RecordingStore(data_dir / "recordings",
                                                  config["http"]["max_upload_bytes"]))
    # a bus recording keeps the parameter set in force and the embedded emulator's scenario
    embedded = config["embedded"]
    state.recordings.context = lambda: (
        state.params.params, embedded["scenario"] if embedded["emulator"] else None)
    return state


_LINEAR_CACHE: dict[tuple[int, str], object] = {}


def linear_model(version) -> object:
    """The linearized twin of a parameter version (cached: a linearization takes ~0.1 s)."""
    from twin.model.car import CarModel
    from twin.model.linear import linearize
    key = (version.number, version.created_utc)
    if key not in _LINEAR_CACHE:
        if len(_LINEAR_CACHE) > 16:
            _LINEAR_CACHE.clear()
        _LINEAR_CACHE[key] = linearize(CarModel(version.params, "twin"))
    return _LINEAR_CACHE[key]
