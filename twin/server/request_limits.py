"""The bounds of request fields that the server enforces, read from the configuration in
force, so that the request models (and so the OpenAPI schema) state the same numbers.

:func:`twin.server.app.create_app` builds one :class:`RequestLimits` per app and the
routes with bounded requests from it (``configured_router`` of each route module).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RequestLimits:
    """Each bound with the config key it comes from."""

    name_chars: int             # [uploads] max_name_chars: a file name's characters
    window_max_s: float         # [live] buffer_s: what the server keeps of a car
    amplitude_max_N: float      # [ident_runs] max_amplitude_N: the tower's force limit
    steps_max: int              # [ident_runs] max_steps: steps a run may ask for
    frequency_below_hz: float   # ident [plan] fs_hz / 4: every step's frequency under it
    amplitude_default_N: float  # ident [plan] amplitude_N: a run's force unless it says
    actuator_default: str       # ident [plan] actuator: "1", "2" or "both"
    deflection_scale_min: float  # [scene] deflection_scale_min
    deflection_scale_max: float  # [scene] deflection_scale_max


def request_limits(state) -> RequestLimits:
    """The limits of a :class:`~twin.server.state.ServerState`: its server config, and
    the identification config of its runs (the project's when it has none)."""
    cfg = state.config
    if state.ident is not None:
        ident_cfg = state.ident.ident_cfg
    else:
        from twin.ident.config import load_config
        ident_cfg = load_config()
    runs, scene = cfg["ident_runs"], cfg["scene"]
    return RequestLimits(
        name_chars=state.recordings.limits["max_name_chars"],
        window_max_s=cfg["live"]["buffer_s"],
        amplitude_max_N=runs["max_amplitude_N"], steps_max=runs["max_steps"],
        # twin.server.ident_runs refuses a step at or above a quarter of the plan's rate
        frequency_below_hz=ident_cfg["plan"]["fs_hz"] / 4,
        amplitude_default_N=ident_cfg["plan"]["amplitude_N"],
        actuator_default=ident_cfg["plan"]["actuator"],
        deflection_scale_min=scene["deflection_scale_min"],
        deflection_scale_max=scene["deflection_scale_max"])
