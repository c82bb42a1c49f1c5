"""The damping actuators' PMLSM (paper eq. 7 to 10) and their current drives.

Physical facts: the force constant (3/2)(pi/tau)(Z_p/2) lambda_af from Table 1; the
electrical power balance u.i = R i^2 + f v (the back-EMF power is the mechanical power);
the PI current loop tuned by pole-zero cancellation is a first-order lag with the
configured bandwidth, settles to the commanded force, and at high stroke speed the
back-EMF exhausts the voltage: the drive saturates and says so.
"""

import math
import tomllib

import numpy as np
import pytest

from twin.errors import InputError
from twin.model.pmlsm import CurrentControlledDrive, IdealDrive, MotorConstants, make_drive
from twin.params import default_params_path

RAW = tomllib.loads(default_params_path().read_text())
T1 = RAW["pmlsm"]


def test_force_constant_from_table1(params):
    k = 1.5 * (math.pi / T1["pole_pitch_m"]) * (T1["pole_pairs"] / 2) * T1["lambda_af_Vs"]
    assert k == pytest.approx(280.6, abs=0.05)
    motor = MotorConstants.from_params(params)
    assert motor.force_constant_N_per_A == pytest.approx(k, rel=1e-12)
    st = IdealDrive(motor).step(561.2, 0.0, 1e-3)
    assert st.i_q_A == pytest.approx(561.2 / k) and st.force_N == 561.2


@pytest.mark.parametrize("pole_pairs", [2, 4])
@pytest.mark.parametrize("v", [-0.3, 0.0, 0.25])
def test_power_balance_ideal(v, pole_pairs):
    """(3/2)(u_q i_q + u_d i_d) = (3/2) R (i_q^2 + i_d^2) + f v, i.e. the back-EMF power
    (3/2) lambda w_r i_q equals f v, for any number of poles."""
    motor = MotorConstants(T1["L_dq_H"], T1["R_s_ohm"], T1["lambda_af_Vs"],
                           T1["pole_pitch_m"], pole_pairs)
    f = 400.0
    s = IdealDrive(motor).step(f, v, 1e-3)
    w_r = motor.electrical_speed_rad_s(v)
    assert 1.5 * motor.lambda_Vs * w_r * s.i_q_A == pytest.approx(f * v, abs=1e-9)
    p_el = 1.5 * (s.u_q_V * s.i_q_A + s.u_d_V * s.i_d_A)
    p_cu = 1.5 * motor.R_ohm * (s.i_q_A**2 + s.i_d_A**2)
    assert p_el == pytest.approx(p_cu + f * v, rel=1e-12, abs=1e-9)


def test_power_balance_pi_drive_steady(params):
    """The same balance for the PI drive in steady state at constant speed (the
    inductance stores no more energy)."""
    drive = CurrentControlledDrive.from_params(params)
    v = 0.2
    for _ in range(200):
        s = drive.step(300.0, v, 1e-3)
    assert s.force_N == pytest.approx(300.0, rel=1e-4)
    p_el = 1.5 * (s.u_q_V * s.i_q_A + s.u_d_V * s.i_d_A)
    p_cu = 1.5 * T1["R_s_ohm"] * (s.i_q_A**2 + s.i_d_A**2)
    assert p_el == pytest.approx(p_cu + s.force_N * v, rel=1e-4)


def step_response(drive, f_cmd, v, T, n):
    return np.array([drive.step(f_cmd, v, T).force_N for _ in range(n)])


def test_pi_step_response_first_order(params):
    """Force step 500 N at standstill: 63 % reached at 1/(2 pi f_c) within 10 %, no
    overshoot (first order), and it settles to the command."""
    drive = make_drive(params, "pi")
    rate = RAW["current_control"]["loop_rate_hz"]
    fc = RAW["current_control"]["bandwidth_hz"]
    T = 1.0 / rate
    f = step_response(drive, 500.0, 0.0, T, 200)
    t = T * np.arange(1, len(f) + 1)
    k = int(np.argmax(f >= 0.632 * 500.0))
    t63 = t[k - 1] + (0.632 * 500 - f[k - 1]) / (f[k] - f[k - 1]) * T
    assert t63 == pytest.approx(1 / (2 * math.pi * fc), rel=0.1)
    # first order: no overshoot beyond the discretization's slow tail (< 0.1 %)
    assert f.max() <= 500.0 * 1.001
    assert f[-1] == pytest.approx(500.0, rel=1e-3)
    # a bandwidth twice as high halves the time constant: the test sees the setting
    fast = CurrentControlledDrive(drive.motor, rate, 2 * fc, RAW["current_control"]["u_max_V"])
    f2 = step_response(fast, 500.0, 0.0, T, 200)
    assert np.argmax(f2 >= 0.632 * 500) < k


def test_pi_drive_saturates_at_high_speed(params):
    """At a stroke speed whose back-EMF lambda w_r exceeds u_max (here 1.5x), the drive
    cannot build the current: the voltage sits at the limit, the force falls short (it
    even brakes), and it reports saturated=True; at standstill it does not."""
    drive = make_drive(params, "pi")
    motor = drive.motor
    u_max = RAW["current_control"]["u_max_V"]
    v = 1.5 * u_max / (motor.lambda_Vs * motor.speed_factor_rad_per_m)
    for _ in range(100):
        s = drive.step(300.0, v, 1e-3)
    assert s.saturated
    assert math.hypot(s.u_q_V, s.u_d_V) == pytest.approx(u_max, rel=1e-9)
    assert s.force_N < 0.5 * 300.0
    drive.reset()
    for _ in range(100):
        s = drive.step(300.0, 0.0, 1e-3)
    assert not s.saturated and s.force_N == pytest.approx(300.0, rel=1e-4)


def test_drive_rejects_bad_settings(params):
    with pytest.raises(InputError):
        make_drive(params, "magic")
    motor = MotorConstants.from_params(params)
    with pytest.raises(InputError):
        CurrentControlledDrive(motor, 1000.0, 300.0, 300.0)
