"""One way to check a settings file (twin.tomlconfig): the kinds of keys, and the files
that use them (scenarios, the [scene] table, experiments) refusing a bad value with the
file and the key named, in one wording."""

from __future__ import annotations

import math

import pytest

from twin.errors import InputError
from twin.params import config_dir
from twin.server.scene_geometry import check_scene_config
from twin.sim.experiments import load_experiment
from twin.tomlconfig import (
    AnyOf,
    Choice,
    Flag,
    IncreasingPair,
    Integer,
    ListOf,
    Number,
    PerAxis,
    Rgb,
    Text,
    Vector,
    read_toml,
)
from twin.tower.scenario import load_scenario

AUTO_OR_S = AnyOf((Number("non_negative"), Choice(("auto",))))
ACCEPTED = [
    (Number(), 2, 2.0), (Number("non_negative"), 0, 0.0), (Number("any"), -1.5, -1.5),
    (Number(high=1.0), 1, 1.0), (Number(finite=False), math.inf, math.inf),
    (Integer(choices=(1, 2)), 2, 2), (Integer(minimum=1), 7, 7),
    (Choice(("pi", "ideal")), "pi", "pi"), (Text(), "car1", "car1"),
    (Vector(3), [1, 2, 3], [1.0, 2.0, 3.0]), (ListOf(Number(), 1), [0.5], [0.5]),
    (PerAxis(Number("any")), -0.2, [-0.2] * 3), (PerAxis(), [1, 2, 3], [1.0, 2.0, 3.0]),
    (IncreasingPair(), [-1, 2], [-1.0, 2.0]), (Rgb(), [0, 128, 255], (0, 128, 255)),
    (Flag(), False, False), (AUTO_OR_S, 0, 0.0), (AUTO_OR_S, "auto", "auto"),
]
REFUSED = [
    (Number(), 0), (Number(), True), (Number(), "1"), (Number(), math.nan),
    (Number(), math.inf), (Number("non_negative"), -1e-9), (Number(high=1.0), 1.5),
    (Number(finite=False), -math.inf), (Number(finite=False), math.nan),
    (Integer(choices=(1, 2)), 3), (Integer(), 1.0), (Integer(minimum=1), 0),
    (Choice(("pi", "ideal")), "PI"), (Text(), 5), (Vector(3), [1, 2]),
    (Vector(2, Number()), [1, 0]), (ListOf(Number(), 1), []), (ListOf(Number()), [1, -1]),
    (PerAxis(), [1, 2]), (IncreasingPair(), [2, 1]), (Rgb(), [0, 0, 256]),
    (Rgb(), [0, 0.5, 1]), (Flag(), 1), (Flag(), "true"), (AUTO_OR_S, -1), (AUTO_OR_S, "Auto"),
]


@pytest.mark.parametrize(("kind", "value", "out"), ACCEPTED)
def test_each_kind_returns_the_value_as_the_code_uses_it(kind, value, out):
    got = kind.check(value, "f.toml: key 's.k'")
    assert got == out and type(got) is type(out)


@pytest.mark.parametrize(("kind", "value"), REFUSED)
def test_each_kind_refuses_what_it_is_not_naming_the_key(kind, value):
    with pytest.raises(InputError, match=r"^f\.toml: key 's\.k(\[\d+\])?' = .*: expected "):
        kind.check(value, "f.toml: key 's.k'")


def _scenario_with(tmp_path, text: str) -> InputError:
    bad = tmp_path / "bad.toml"
    bad.write_text(f'schema = "multi-twin.scenario.v1"\nbase = "{load_scenario().source}"\n'
                   + text)
    with pytest.raises(InputError) as err:
        load_scenario(bad)
    return err.value


@pytest.mark.parametrize(("text", "key", "expected"), [
    ("[plant]\ndrive = 'fast'\n", "plant.drive", "one of 'pi', 'ideal'"),
    ("[sensors]\nbatch_samples = 0\n", "sensors.batch_samples", "an integer >= 1"),
    ("[sensors]\nclock_offset_s = nan\n", "sensors.clock_offset_s", "a finite number"),
    ("[excitation]\nactuator = 3\n", "excitation.actuator", "1 or 2"),
    ("[excitation]\nfrequencies_hz = [5.0, -1.0]\n", "excitation.frequencies_hz[1]",
     "a finite number > 0"),
    ("[effects.delay]\nstream = 'travel'\ndelay_s = 0.01\n", "effects.delay.stream",
     "one of 'cabin', 'sledge', 'actuator'"),
    ("[effects.friction]\ntorque_Nm = [1, 2]\nsmoothing_rad_s = 0.01\n",
     "effects.friction.torque_Nm", "or a list of three"),
])
def test_a_scenario_names_its_file_and_key(tmp_path, text, key, expected):
    msg = str(_scenario_with(tmp_path, text))
    assert msg.startswith(f"{tmp_path / 'bad.toml'}: key '{key}' = ")
    assert expected in msg


@pytest.mark.parametrize(("key", "value", "expected"), [
    ("cabin_opacity", 1.5, "<= 1"), ("cabin_size_m", [1, 2], "a list of 3"),
    ("frame_post_x_range_from_Bs_m", [0.2, 0.1], "increasing pair"),
    ("color_rail_rgb", [0, 0, 300], "[r, g, b]"), ("deflection_about", "top", "'rest'"),
    ("residual_colormap_rgb", [[0, 0, 0]], "2 or more"),
    ("playback_speeds", [], "1 or more"),
])
def test_the_scene_table_names_its_key(key, value, expected):
    table = dict(read_toml(config_dir() / "server.toml")["scene"], **{key: value})
    with pytest.raises(InputError, match=rf"^server\.toml: key 'scene\.{key}'") as err:
        check_scene_config(table, "server.toml")
    assert expected in str(err.value)
    with pytest.raises(InputError, match="unknown key 'scene.colour'"):
        check_scene_config(dict(table, colour=1), "server.toml")


def test_an_experiment_names_its_file_and_key(tmp_path):
    good = (config_dir() / "experiments" / "fig6.toml").read_text()
    bad = tmp_path / "exp.toml"
    bad.write_text(good.replace("[run]", "[run]\nspeed = 2", 1))
    with pytest.raises(InputError, match=rf"{bad}: unknown key 'run.speed'"):
        load_experiment(bad)
    assert load_experiment(config_dir() / "experiments" / "fig6.toml").fs_hz > 0
