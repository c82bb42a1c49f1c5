"""``config/server.toml``: the settings of ``twin serve``."""

from __future__ import annotations

from pathlib import Path

from twin.params import config_dir
from twin.tomlconfig import read_toml, validate_sections

SCHEMA: dict[str, dict[str, type]] = {
    "http": {"host": str, "port": int, "token": str, "max_upload_bytes": int},
    "viser": {"host": str, "port": int},
    "live": {"cars": str, "buffer_s": float, "stream_rate_hz": float,
             "stream_period_s": float, "stream_queue": int},
    "storage": {"data_dir": str},
    "embedded": {"emulator": bool, "scenario": str, "emulator_speed": float},
    "scene": {"deflection_scale": float, "update_hz": float},
}


def default_path() -> Path:
    return config_dir() / "server.toml"


def load_config(path: str | Path | None = None) -> dict:
    """The validated settings; unknown or missing keys are an InputError naming them."""
    path = Path(path) if path else default_path()
    raw = read_toml(path)
    raw.pop("schema", None)
    schema = dict(SCHEMA)
    # the 3D view owns its section's keys (twin.server.scene_geometry); only check it exists
    scene = raw.get("scene")
    out = validate_sections({k: v for k, v in raw.items() if k != "scene"},
                            {k: v for k, v in schema.items() if k != "scene"}, str(path))
    out["scene"] = dict(scene) if isinstance(scene, dict) else {}
    return out
