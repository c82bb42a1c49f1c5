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
