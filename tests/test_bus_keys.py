"""A car's id is parsed in one place: its name ``tower/car`` and its key bases."""

import pytest

from twin.bus.keys import CarKeys
from twin.errors import InputError


@pytest.mark.parametrize("text", ["rottweil/car1", "multi/rottweil/car1",
                                  "twin/rottweil/car1"])
def test_a_name_or_either_key_base_gives_the_same_car(text):
    keys = CarKeys.parse(text)
    assert keys == CarKeys("rottweil", "car1")
    assert (keys.name, keys.base, keys.twin_base) == (
        "rottweil/car1", "multi/rottweil/car1", "twin/rottweil/car1")


@pytest.mark.parametrize("text", ["car1", "a/b/c", "other/rottweil/car1", "rottweil/car 1",
                                  "rottweil/*", "multi/rottweil", ""])
def test_anything_else_is_refused_with_what_is_wrong(text):
    with pytest.raises(InputError, match="car"):
        CarKeys.parse(text)


def test_every_stream_a_gateway_sends_has_its_key_and_the_runner_its_stream():
    from twin.bus import wire
    from twin.bus.keys import SENSOR_PATHS, parse_sensor_key
    from twin.live.runner import STREAM_OF_KEY
    car = CarKeys("rottweil", "car1")
    assert set(SENSOR_PATHS) == set(wire.STREAM_KIND)
    named = {"cabin": car.imu("cabin"), "sledge": car.imu("sledge"),
             "actuator1": car.actuator_state(1), "actuator2": car.actuator_state(2),
             "travel": car.travel, wire.CAR_FRAME_STREAM: car.frame}
    assert {s: car.sensor(s) for s in SENSOR_PATHS} == named
    for stream, key in named.items():
        parsed = parse_sensor_key(key)
        assert parsed is not None and parsed[0] == car
        assert STREAM_OF_KEY[parsed[1]] == stream
