"""zenoh session helpers: peer mode on loopback (the default) or client to a router.

Settings come from ``config/bus.toml``; command-line options override single values.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

from twin.errors import InputError
from twin.params import config_dir
from twin.tomlconfig import read_toml

BUS_SCHEMA = "multi-twin.bus.v1"


@dataclass(frozen=True)
class BusConfig:
    mode: str = "peer"
    hub: str = "tcp/127.0.0.1:7447"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    gossip: bool = True
    tower: str = "rottweil"
    car: str = "car1"
    bridge_bind: str = "127.0.0.1:0"  # [bridge] bind: where twin bridge takes UDP datagrams
    bridge_max_datagram_bytes: int = 65507  # [bridge] max_datagram_bytes
    extra: dict = field(default_factory=dict)

    def with_hub(self, hub: str | None) -> BusConfig:
        return self if hub is None else replace(self, hub=hub)

    def zenoh_json(self, is_hub: bool) -> str:
        """The zenoh configuration: the hub listens on ``hub``; others connect to it."""
        if self.mode == "client":
            cfg = {"mode": "client", "connect": {"endpoints": [self.hub, *self.connect]}}
        else:
            listen = [self.hub] if is_hub else list(self.listen)
            connect = list(self.connect) if is_hub else [self.hub, *self.connect]
            cfg = {"mode": "peer", "listen": {"endpoints": listen},
                   "connect": {"endpoints": connect}}
        cfg["scouting"] = {"multicast": {"enabled": self.multicast_scouting},
                           "gossip": {"enabled": self.gossip}}
        return json.dumps(cfg)


def router_json(listen: str, multicast_scouting: bool = False) -> str:
    """A zenoh router that listens on ``listen`` (for clients on several machines)."""
    return json.dumps({"mode": "router", "listen": {"endpoints": [listen]},
                       "scouting": {"multicast": {"enabled": multicast_scouting},
                                    "gossip": {"enabled": True}}})


def load_bus_config(path: str | Path | None = None) -> BusConfig:
    path = Path(path) if path is not None else config_dir() / "bus.toml"
    raw = read_toml(path)
    if raw.get("schema") != BUS_SCHEMA:
        raise InputError(f"{path}: key 'schema': expected {BUS_SCHEMA!r}")
    known = {"session": {"mode", "hub", "listen", "connect", "multicast_scouting", "gossip"},
             "car": {"tower", "car"}, "bridge": {"bind", "max_datagram_bytes"}}
    prefix = {"bridge": "bridge_"}  # BusConfig's field of [bridge] bind is bridge_bind
    values: dict = {}
    for section, keys in known.items():
        for key, value in raw.get(section, {}).items():
            if key not in keys:
                raise InputError(f"{path}: unknown key '{section}.{key}'")
            name = prefix.get(section, "") + key
            values[name] = tuple(value) if isinstance(value, list) else value
    for key in raw:
        if key not in (*known, "schema"):
            raise InputError(f"{path}: unknown key '{key}'")
    cfg = BusConfig(**values)
    if cfg.mode not in ("peer", "client"):
        raise InputError(f"{path}: key 'session.mode': 'peer' or 'client', got {cfg.mode!r}")
    return cfg


def open_session(cfg: BusConfig, is_hub: bool = False):
    """Open a zenoh session; a busy hub port gives a clear error."""
    import zenoh
    try:
        return zenoh.open(zenoh.Config.from_json5(cfg.zenoh_json(is_hub)))
    except Exception as exc:  # zenoh raises ZError with the reason in the text
        raise InputError(f"cannot open zenoh session ({cfg.mode}, hub {cfg.hub}): {exc}") \
            from None
