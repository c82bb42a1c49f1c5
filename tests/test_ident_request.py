"""One request for an identification run: the API's model and the run's own check take
a field left out from the same place, the ident config's ``[plan]``."""

import copy

import pytest

from twin.ident.config import load_config
from twin.server.ident_request import parse_request, run_settings
from twin.server.request_limits import RequestLimits
from twin.server.routes.ident import run_request

CAR = "rottweil/car1"


def limits_for(ident_cfg: dict, settings: dict) -> RequestLimits:
    plan = ident_cfg["plan"]
    return RequestLimits(name_chars=100, window_max_s=60.0,
                         amplitude_max_N=settings["max_amplitude_N"],
                         steps_max=settings["max_steps"],
                         frequency_below_hz=plan["fs_hz"] / 4,
                         amplitude_default_N=plan["amplitude_N"],
                         actuator_default=plan["actuator"], deflection_scale_min=0.1,
                         deflection_scale_max=10.0)


@pytest.mark.parametrize("plan", [{}, {"actuator": "2", "amplitude_N": 123.0}])
def test_a_field_left_out_means_the_same_to_the_api_and_to_the_run(plan):
    cfg = copy.deepcopy(load_config())
    cfg["plan"].update(plan)
    settings = run_settings(None)
    body = {"car": CAR, "frequencies_hz": [5.0]}
    api = run_request(limits_for(cfg, settings))(**body)
    spec = parse_request(body, cfg, None, settings)
    assert (api.actuator, api.amplitude_N) == (spec.actuator, spec.amplitude_N)
    assert (spec.actuator, spec.amplitude_N) == (cfg["plan"]["actuator"],
                                                 cfg["plan"]["amplitude_N"])
    # and what the API passes on is checked to the same run
    assert parse_request(api.model_dump(exclude_none=True), cfg, None, settings) == spec


def test_the_config_refuses_an_actuator_that_is_none(tmp_path):
    from twin.errors import InputError
    from twin.ident.config import default_path
    text = default_path().read_text().replace('actuator = "both"', 'actuator = "3"', 1)
    bad = tmp_path / "ident.toml"
    bad.write_text(text)
    with pytest.raises(InputError, match=r"ident.toml.*plan.actuator"):
        load_config(bad)
