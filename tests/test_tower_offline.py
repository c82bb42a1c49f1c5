"""The tower emulator without the bus: scenarios, plant, safety of commands."""

import numpy as np
import pytest

from twin.bus.stream import DropLog
from twin.errors import InputError
from twin.tower.emulator import Emulator
from twin.tower.ride import trip_profile
from twin.tower.safety import CommandChannel
from twin.tower.scenario import EFFECTS, MUJOCO_ONLY, load_scenario

SAFETY = {"force_limit_N": 800.0, "frequency_limit_hz": 40.0, "watchdog_s": 0.02,
          "ramp_s": 0.05, "standstill_speed_m_s": 0.01}


def test_trip_is_jerk_limited_and_arrives():
    s, v, a = trip_profile(20.0, 1.5, 0.5, 1.0, 1e-3)
    assert abs(s[-1] - 20.0) < 1e-9 and abs(v[-1]) < 1e-3
    assert np.max(np.abs(np.diff(a))) / 1e-3 <= 1.0 + 1e-6
    assert 0.49 < a.max() <= 0.5 + 1e-9 and 1.45 < v.max() <= 1.5 + 1e-9


def test_scenario_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    base = load_scenario().source
    bad.write_text(f'schema = "multi-twin.scenario.v1"\nbase = "{base}"\n[sensors]\n'
                   'fs_hz = -1\n')
    with pytest.raises(InputError, match="sensors.fs_hz"):
        load_scenario(bad)
    bad.write_text(f'schema = "multi-twin.scenario.v1"\nbase = "{base}"\n'
                   '[effects.warp_drive]\nx = 1\n')
    with pytest.raises(InputError, match="unknown effect 'effects.warp_drive'"):
        load_scenario(bad)


def test_sensors_read_gravity_noise_and_the_clock():
    em = Emulator(load_scenario())
    blocks = [em.step_block() for _ in range(50)]
    cabin = np.vstack([b.cabin for b in blocks])
    assert abs(np.median(cabin[:, 2]) - 9.81) < 0.1         # a resting IMU reads +g on z
    noise = np.vstack([b.cabin - b.truth_cabin for b in blocks])[:, :3]
    sens = em.scenario["sensors"]
    assert np.allclose(noise.std(0), sens["accel_noise_m_s2"], rtol=0.15)
    assert np.allclose(noise.mean(0), sens["accel_bias_m_s2"], atol=0.002)
    t0 = [b.t0_ns for b in blocks]
    assert np.all(np.diff(t0) == 10 * blocks[0].dt_ns)
    assert blocks[0].dt_ns != 1_000_000                     # the sensor clock drifts


def test_commands_refused_limited_and_ramped_down():
    drops = DropLog()
    ch = CommandChannel("k", SAFETY, 1e-3, drops)
    assert not ch.offer(np.full(10, 900.0), 0.0)            # force limit
    assert not ch.offer(np.array([0.0, 700.0]), 0.0)        # slew: far above 40 Hz
    assert not ch.offer(np.full(10, 10.0), 0.5)             # car travels
    ramp = np.linspace(0, 100, 50)
    assert ch.offer(ramp, 0.0)
    out = ch.next_setpoints(200)
    assert np.allclose(out[:50], ramp)
    assert out[50:70].max() == pytest.approx(100.0)          # held until the watchdog
    assert out[-1] == 0.0                                   # then ramped to zero
    ch.offer(np.full(5, 100.0), 0.0)
    ch.abort()
    assert not ch.offer(np.full(5, 50.0), 0.0)
    assert ch.next_setpoints(100)[-1] == 0.0
    reasons = {r for (_, r) in drops.counts}
    assert {"refused: force limit", "refused: frequency limit", "refused: car travels",
            "refused: aborted"} <= reasons


@pytest.mark.slow
def test_scenario_to_file_is_a_recording_comfort_can_rate(tmp_path, capsys):
    """`twin emulate --to-file` writes the interchange CSV; `twin comfort` rates it and
    finds the ride the scenario drives (20 m up at up to 1.5 m/s, 0.5 m/s^2). The
    cabin floor also vibrates, so its peak acceleration exceeds the profile's; the A95
    acceleration is the travel's."""
    import json

    from twin.cli import main
    out = tmp_path / "ride.csv"
    assert main(["emulate", "--to-file", str(out), "--duration", "25", "--json"]) == 0
    capsys.readouterr()
    assert main(["comfort", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    trip = load_scenario()["ride"]["trips"][0]
    motion = report["motion"]
    assert motion["travel_distance_m"] == pytest.approx(trip[1], rel=0.02)
    assert motion["max_velocity_mps"] == pytest.approx(trip[2], rel=0.02)
    assert motion["a95_acceleration_mps2"] == pytest.approx(trip[3], rel=0.05)
    assert motion["max_acceleration_mps2"] >= motion["a95_acceleration_mps2"]
    assert report["fs_hz"] == pytest.approx(1000.0, rel=1e-4)


def test_to_file_needs_a_duration(capsys):
    from twin.cli import main
    assert main(["emulate", "--to-file", "x.csv"]) == 2
    assert "--duration" in capsys.readouterr().err


@pytest.mark.parametrize("name", [e for e in EFFECTS if e not in MUJOCO_ONLY])
def test_each_effect_file_changes_what_the_tower_reports(name):
    """Each scenario file switches its effect on over the demo: with the same seed, the
    cabin IMU (or, for the actuator lag, the force reported against the force applied)
    differs from the effect-free plant's while the actuators excite the car."""
    from pathlib import Path
    path = Path(load_scenario().source).parent / f"{name}.toml"
    with_effect = load_scenario(path)
    assert list(with_effect.effects) == [name]
    plain = with_effect.with_effects({})
    a, b = Emulator(with_effect), Emulator(plain)
    blocks = [(a.step_block(), b.step_block()) for _ in range(80)]
    if name == "actuator_lag":
        gap = max(np.abs(x.actuator[:, 0, 0] - x.force_applied[:, 0]).max() for x, _ in blocks)
        plain_gap = max(np.abs(y.actuator[:, 0, 0] - y.force_applied[:, 0]).max()
                        for _, y in blocks)
        assert gap > 10 * plain_gap
        return
    diff = max(np.abs(x.truth_cabin - y.truth_cabin).max() for x, y in blocks[40:])
    if name == "delay":  # it moves the samples, not the motion
        diff = max(np.abs(x.cabin - y.cabin).max() for x, y in blocks[40:])
    assert diff > 3 * with_effect["sensors"]["accel_noise_m_s2"]
