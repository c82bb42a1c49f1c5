"""``config/server.toml``: the settings of ``twin serve``."""

from __future__ import annotations

from pathlib import Path

from twin.params import config_dir
from twin.tomlconfig import Flag, Integer, Kind, ListOf, Number, Text, read_toml, validate_sections

SCHEMA: dict[str, dict[str, Kind]] = {
    "http": {"host": Text(), "port": Integer(), "token": Text(), "max_upload_bytes": Integer(),
             "allowed_origins": ListOf(Text())},
    "uploads": {},
    "viser": {"host": Text(), "port": Integer()},
    "live": {"cars": Text(), "worker": Flag(), "buffer_s": Number(), "stream_rate_hz": Number(),
             "stream_period_s": Number(), "remote_poll_s": Number(),
             "remote_ring_batches": Integer()},
    "storage": {"data_dir": Text()},
    "embedded": {"emulator": Flag(), "scenario": Text(), "emulator_speed": Number()},
    "supervision": {"emulator_restart_initial_s": Number(), "emulator_restart_max_s": Number(),
                    "emulator_restart_reset_s": Number(), "car_restart_wait_s": Number(),
                    "car_stale_s": Number()},
    "shutdown": {"deadline_s": Number(), "http_connections_s": Number(), "live_drain_s": Number(),
                 "emulator_kill_margin_s": Number(), "slow_part_s": Number(),
                 "watchdog_grace_s": Number()},
    "fault_bench": {"emulator_speed": Number(), "emulator_kill_after_samples": Integer(),
                    "server_emulator_speed": Number(), "server_samples_before_gap": Integer(),
                    "server_gap_window_s": Number(), "server_run_hz": ListOf(Number(), min_len=1),
                    "server_run_timeout_s": Number(), "flow_before_kill_s": Number(),
                    "flow_after_s": Number(), "record_before_kill_s": Number(),
                    "record_tail_bound_s": Number(), "router_down_s": Number(),
                    "ready_timeout_s": Number(), "flow_timeout_s": Number(),
                    "emulator_recovery_max_s": Number(), "live_recovery_max_s": Number(),
                    "server_recovery_max_s": Number(), "router_recovery_max_s": Number()},
    "stop_bench": {"emulator_speed": Number(), "ws_clients": Integer(),
                   "ws_rcvbuf_bytes": Integer(), "ws_rate_hz": Number(),
                   "kill_after_samples": Integer(), "back_up_settle_s": Number(),
                   "back_up_timeout_s": Number(), "upload_s": Number(), "ready_timeout_s": Number(),
                   "watch_s": Number(), "limit_s": Number()},
    "soak_bench": {"cars": Integer(), "emulator_step_batches": Integer(),
                   "stream_rate_hz": Number(), "browser": Flag(), "chromium": Text(),
                   "warmup_after_buffer_s": Number(), "sample_s": Number(),
                   "rss_slope_max_mib_per_10min": Number(), "fd_slope_max_per_10min": Number(),
                   "ready_timeout_s": Number(), "ready_stale_s": Number(),
                   "drain_timeout_s": Number(), "drain_poll_s": Number(), "keepalive_s": Number()},
    "scene": {},
}


def default_path() -> Path:
    return config_dir() / "server.toml"


def load_config(path: str | Path | None = None) -> dict:
    """The validated settings; unknown or missing keys are an InputError naming them."""
    path = Path(path) if path else default_path()
    raw = read_toml(path)
    raw.pop("schema", None)
    schema = dict(SCHEMA)
    # the 3D view's section has many keys of its own: twin.server.scene_geometry checks it
    from twin.server.scene_geometry import check_scene_config
    own = ("scene", "ident_runs", "uploads")  # sections whose modules check them
    out = validate_sections({k: v for k, v in raw.items() if k not in own},
                            {k: v for k, v in schema.items() if k not in own}, str(path))
    from twin.server.origins import check_origins
    from twin.server.recordings import check_upload_limits
    out["http"]["allowed_origins"] = check_origins(out["http"]["allowed_origins"],
                                                   f"{path}: key 'http.allowed_origins'")
    out["uploads"] = check_upload_limits(raw.get("uploads", {}), f"{path}: [uploads]")
    out["scene"] = check_scene_config(raw.get("scene", {}), f"{path}: [scene]")
    from twin.server.ident_request import check_run_settings
    out["ident_runs"] = check_run_settings(raw.get("ident_runs", {}), str(path))
    return out
