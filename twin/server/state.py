"""Everything one ``twin serve`` process holds, built once and handed to the routes."""

from __future__ import annotations

import logging
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path

from twin import params as params_mod
from twin.server.live_hub import LiveHub
from twin.server.params_store import ParamsStore
from twin.server.recordings import RecordingStore

log = logging.getLogger("twin.server")

SHUTDOWN_DRAIN_S = 2.0  # the live twin's queue worked off at most this long on stop
DEFAULT_RECORD_KEYS = ["multi/**", "twin/*/*/predicted/**", "twin/*/*/residual/**"]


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
    ident: object = None  # twin.server.ident_runs.IdentRunManager
    scene: object = None  # twin.server.scene.CarScene
    viser_url: str | None = None
    emulator_status: str | None = None  # None: not embedded; "running"; "exited with code N"
    scene_car: str | None = None  # tower/car shown in the 3D view (None: the first seen)
    deflection_scale: float = 1.0
    scene_recording: str | None = None  # the recording the 3D view plays back
    started_s: float = field(default_factory=time.monotonic)

    @property
    def uptime_s(self) -> float:
        return time.monotonic() - self.started_s

    def close(self) -> None:
        # a server that stops need not work off a backlog (a recording would)
        for part, kwargs in ((self.ident, {}), (self.live, {"drain_s": SHUTDOWN_DRAIN_S})):
            if part is not None:
                try:
                    part.close(**kwargs)
                except Exception:  # a failing part must not keep the others open
                    log.exception("closing %s", type(part).__name__)
        if self.recordings.active is not None:
            self.recordings.stop()


def resolve_token(configured: str, environment: str | None) -> tuple[str, bool]:
    """The API token and whether it was made up now (then the server prints it)."""
    if configured:
        return configured, False
    if environment:
        return environment, False
    return secrets.token_urlsafe(18), True


def build_state(config: dict, token: str, data_dir: Path,
                initial: params_mod.Params) -> ServerState:
    data_dir.mkdir(parents=True, exist_ok=True)
    return ServerState(config=config, token=token, data_dir=data_dir,
                       params=ParamsStore(data_dir / "params", initial),
                       hub=LiveHub(config["live"]["buffer_s"]),
                       recordings=RecordingStore(data_dir / "recordings",
                                                 config["http"]["max_upload_bytes"]))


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
