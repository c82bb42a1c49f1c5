"""``config/server.toml``: the settings of ``twin serve``."""

from __future__ import annotations

from pathlib import Path

from twin.params import config_dir
from twin.tomlconfig import read_toml, validate_sections

SCHEMA: dict[str, dict[str, type]] = {
    "http": {"host": str, "port": int, "token": str, "max_upload_bytes": int,
             "allowed_origins": list},
    "uploads": {},
    "viser": {"host": str, "port": int},
    "live": {"cars": str, "worker": bool, "buffer_s": float, "stream_rate_hz": float,
             "stream_period_s": float},
    "storage": {"data_dir": str},
    "embedded": {"emulator": bool, "scenario": str, "emulator_speed": float},
    "supervision": {"emulator_restart_initial_s": float, "emulator_restart_max_s": float,
                    "emulator_restart_reset_s": float, "car_restart_wait_s": float,
                    "car_stale_s": float},
    "shutdown": {"deadline_s": float, "http_connections_s": float, "live_drain_s": float,
                 "emulator_kill_margin_s": float, "slow_part_s": float,
                 "watchdog_grace_s": float},
    "fault_bench": {"emulator_speed": float, "emulator_kill_after_samples": int,
                    "server_emulator_speed": float, "server_samples_before_gap": int,
                    "server_gap_window_s": float, "server_run_hz": list,
                    "server_run_timeout_s": float, "flow_before_kill_s": float,
                    "flow_after_s": float, "record_before_kill_s": float,
                    "record_tail_bound_s": float, "router_down_s": float,
                    "ready_timeout_s": float, "flow_timeout_s": float,
                    "emulator_recovery_max_s": float, "live_recovery_max_s": float,
                    "server_recovery_max_s": float, "router_recovery_max_s": float},
    "stop_bench": {"emulator_speed": float, "ws_clients": int, "ws_rcvbuf_bytes": int,
                   "ws_rate_hz": float, "kill_after_samples": int,
                   "back_up_settle_s": float, "back_up_timeout_s": float, "upload_s": float,
                   "ready_timeout_s": float, "watch_s": float, "limit_s": float},
    "soak_bench": {"cars": int, "emulator_step_batches": int, "stream_rate_hz": float,
                   "browser": bool, "chromium": str, "warmup_after_buffer_s": float,
                   "sample_s": float,
                   "rss_slope_max_mib_per_10min": float, "fd_slope_max_per_10min": float,
                   "ready_timeout_s": float, "ready_stale_s": float,
                   "drain_timeout_s": float, "drain_poll_s": float, "keepalive_s": float},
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
