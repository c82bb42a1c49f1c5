"""The damping actuators' electrics: a surface-magnet PMLSM (paper eq. 7 to 10).

In the rotor dq frame (eq. 8, with the time derivatives the PDF text dropped)::

    u_q = R_s i_q + L di_q/dt + w_r L i_d + lambda_af w_r
    u_d = R_s i_d + L di_d/dt - w_r L i_q

with L = L_d = L_q (surface magnets). The electrical angular frequency follows the stroke
speed v (eq. 7, 9): w_r = (pi / tau) (Z_p / 2) v, and the force (eq. 10) is
f = (3/2) (pi / tau) (Z_p / 2) lambda_af i_q. Both use the same factor, so the
electrical power (3/2) lambda_af w_r i_q equals the mechanical power f v for any Z_p.

Two drives: :class:`IdealDrive` (the paper's assumption: the force follows the command)
and :class:`CurrentControlledDrive` (a digital PI current loop with a voltage limit,
whose lag the paper leaves out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from twin.errors import InputError
from twin.params import Params


@dataclass(frozen=True)
class MotorConstants:
    L_H: float
    R_ohm: float
    lambda_Vs: float
    pole_pitch_m: float
    pole_pairs: int

    @classmethod
    def from_params(cls, params: Params) -> MotorConstants:
        v = params.values
        return cls(v["pmlsm.L_dq_H"], v["pmlsm.R_s_ohm"], v["pmlsm.lambda_af_Vs"],
                   v["pmlsm.pole_pitch_m"], v["pmlsm.pole_pairs"])

    @property
    def speed_factor_rad_per_m(self) -> float:
        """w_r per stroke speed: (pi / tau) (Z_p / 2), eq. (9)."""
        return math.pi / self.pole_pitch_m * self.pole_pairs / 2.0

    @property
    def force_constant_N_per_A(self) -> float:
        """f / i_q of eq. (10): about 281 N/A with Table 1."""
        return 1.5 * self.speed_factor_rad_per_m * self.lambda_Vs

    def electrical_speed_rad_s(self, stroke_speed_m_s: float) -> float:
        return self.speed_factor_rad_per_m * stroke_speed_m_s


@dataclass
class DriveState:
    """One sample of a drive: what a real drive reports."""

    force_N: float
    i_q_A: float
    i_d_A: float
    u_q_V: float
    u_d_V: float
    saturated: bool = False


class IdealDrive:
    """The paper's ideal current controller: the force follows its command at once."""

    def __init__(self, motor: MotorConstants):
        self.motor = motor

    def reset(self) -> None:
        pass

    def step(self, force_cmd_N: float, stroke_speed_m_s: float, dt_s: float) -> DriveState:
        m = self.motor
        i_q = force_cmd_N / m.force_constant_N_per_A
        w_r = m.electrical_speed_rad_s(stroke_speed_m_s)
        return DriveState(force_cmd_N, i_q, 0.0, m.R_ohm * i_q + m.lambda_Vs * w_r,
                          -w_r * m.L_H * i_q)


class CurrentControlledDrive:
    """PMLSM with a digital PI current controller on i_d and i_q (eq. 8).

    The PI gains cancel the electrical pole (K_p = L w_c, K_i = R w_c), so the current
    loop is first order with bandwidth w_c when no limit is hit. The voltage vector is
    limited to ``u_max_V`` in magnitude; the integrators stop while it is (anti-windup).
    Between controller samples the voltage is held and the RL circuit is integrated
    exactly, with back-EMF and dq cross-coupling held for the sub-step.
    """

    def __init__(self, motor: MotorConstants, loop_rate_hz: float, bandwidth_hz: float,
                 u_max_V: float):
        if bandwidth_hz >= loop_rate_hz / 4:
            raise InputError(f"current loop bandwidth {bandwidth_hz} Hz too close to its "
                             f"rate {loop_rate_hz} Hz (need < rate / 4)")
        self.motor = motor
        self.T = 1.0 / loop_rate_hz
        wc = 2 * math.pi * bandwidth_hz
        self.kp = motor.L_H * wc
        self.ki = motor.R_ohm * wc
        self.u_max = u_max_V
        self._decay = math.exp(-motor.R_ohm * self.T / motor.L_H)
        self.reset()

    @classmethod
    def from_params(cls, params: Params) -> CurrentControlledDrive:
        v = params.values
        return cls(MotorConstants.from_params(params), v["current_control.loop_rate_hz"],
                   v["current_control.bandwidth_hz"], v["current_control.u_max_V"])

    def reset(self) -> None:
        self.i_q = self.i_d = 0.0
        self.int_q = self.int_d = 0.0
        self.u_q = self.u_d = 0.0
        self._carry_s = 0.0

    def step(self, force_cmd_N: float, stroke_speed_m_s: float, dt_s: float) -> DriveState:
        """Run the current loop for ``dt_s`` (a whole number of its periods, carried over
        otherwise) and return the state at the end."""
        m = self.motor
        iq_ref = force_cmd_N / m.force_constant_N_per_A
        w_r = m.electrical_speed_rad_s(stroke_speed_m_s)
        self._carry_s += dt_s
        nsub = int(self._carry_s / self.T + 1e-9)
        self._carry_s -= nsub * self.T
        (self.i_q, self.i_d, self.int_q, self.int_d, self.u_q, self.u_d,
         saturated) = _pi_substeps(self.i_q, self.i_d, self.int_q, self.int_d, self.u_q,
                                   self.u_d, iq_ref, w_r, nsub, self.kp, self.ki * self.T,
                                   self.u_max, self._decay, (1.0 - self._decay) / m.R_ohm,
                                   m.L_H, m.lambda_Vs)
        return DriveState(m.force_constant_N_per_A * self.i_q, self.i_q, self.i_d, self.u_q,
                          self.u_d, saturated)


@njit(cache=True, nogil=True)
def _pi_substeps(i_q, i_d, int_q, int_d, u_q, u_d, iq_ref, w_r, nsub, kp, ki_T, u_max,
                 decay, gain, L_H, lambda_Vs):
    """``nsub`` periods of the PI current loop and the RL circuit (compiled: the
    emulator runs 20 per sample per car)."""
    saturated = False
    for _ in range(nsub):
        eq, ed = iq_ref - i_q, -i_d
        uq = kp * eq + int_q
        ud = kp * ed + int_d
        mag = math.hypot(uq, ud)
        if mag > u_max:
            uq, ud = uq * u_max / mag, ud * u_max / mag
            saturated = True
        else:
            int_q += ki_T * eq
            int_d += ki_T * ed
        emf_q = w_r * L_H * i_d + lambda_Vs * w_r
        emf_d = -w_r * L_H * i_q
        i_q = decay * i_q + gain * (uq - emf_q)
        i_d = decay * i_d + gain * (ud - emf_d)
        u_q, u_d = uq, ud
    return i_q, i_d, int_q, int_d, u_q, u_d, saturated


def make_drive(params: Params, kind: str):
    """``"ideal"`` or ``"pi"`` drive for one actuator."""
    if kind == "ideal":
        return IdealDrive(MotorConstants.from_params(params))
    if kind == "pi":
        return CurrentControlledDrive.from_params(params)
    raise InputError(f"unknown drive {kind!r} (choose 'ideal' or 'pi')")
