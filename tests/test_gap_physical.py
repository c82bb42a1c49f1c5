"""The physical range of fitted effect parameters (twin.gap.physical): what a tower can
have is accepted, what it cannot is named."""

import pytest

from twin.gap.physical import out_of_range
from twin.gap.settings import load_settings

SETTINGS = load_settings()


@pytest.mark.parametrize("effect, params, word", [
    ("delay", {"stream": "actuator", "delay_s": -0.00023}, "cannot be read before"),
    ("delay", {"stream": "cabin", "delay_s": 0.05}, "beyond"),
    ("structural_mode", {"f_hz": 24.0, "zeta": 1.2, "gain": 0.5, "mass_kg": 10.0}, "zeta"),
    ("structural_mode", {"f_hz": 300.0, "zeta": 0.03, "gain": 0.5, "mass_kg": 10.0},
     "outside the measured band"),
    ("structural_mode", {"f_hz": 24.0, "zeta": 0.03, "gain": 0.5,
                         "mass_kg": SETTINGS["fit"]["mode_mass_max_kg"]}, "bound"),
    ("actuator_lag", {"bandwidth_hz": 900.0}, "corner"),
    ("friction", {"torque_Nm": -1.0, "smoothing_rad_s": 1e-3}, "torque_Nm"),
    ("force_ripple", {"amplitude": 1.5, "phase_rad": 0.0}, "amplitude"),
    ("stiffness_nonlinearity", {"cubic_ratio_at_1mrad": -0.5}, "tangent stiffness"),
    ("parameter_error", {"changes": {"bodies.frame_cabin.mass_kg": {"fitted": -3.0}}},
     "must be positive"),
])
def test_impossible_parameters_are_named(effect, params, word):
    problems = out_of_range(effect, params, SETTINGS)
    assert problems and word in " ".join(problems), problems


@pytest.mark.parametrize("effect, params", [
    ("delay", {"stream": "cabin", "delay_s": 0.005}),
    ("structural_mode", {"f_hz": 24.7, "zeta": 0.03, "gain": 0.5, "mass_kg": 20.0}),
    ("actuator_lag", {"bandwidth_hz": 15.0}),
    ("friction", {"torque_Nm": 5.0, "smoothing_rad_s": 1e-4}),
    ("force_ripple", {"amplitude": 0.04, "phase_rad": 2.0}),
    ("stiffness_nonlinearity", {"cubic_ratio_at_1mrad": -0.04}),
    ("sensor_misalignment", {"rpy_rad": [0.01, -0.02, 0.015]}),
    ("parameter_error", {"changes": {"bodies.frame_cabin.mass_kg": {"fitted": 331.0}},
                         "c_Nm_per_rad": [8e5, 3e6, 7e5], "d_Nms_per_rad": [2e3, 4e3, 3e3]}),
])
def test_possible_parameters_pass(effect, params):
    assert out_of_range(effect, params, SETTINGS) == []
