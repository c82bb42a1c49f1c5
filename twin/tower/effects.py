"""Unmodelled effects the emulator's plant can switch on (the twin does not know them).

Each effect acts where it would on the tower: on the force the actuators apply, on what
a sensor reads, or (the bearing's stiffness nonlinearity and friction) inside the
mechanics, through the plant model's parameter array. They are applied block by block
with state carried over.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from twin.model import layout as L
from twin.model.layout import rpy_matrix


class StructuralMode:
    """An elastic mode of the cabin (its plate, or the cabin on its passive dampers) seen
    by the cabin IMU: a base-excited oscillator along ``direction``; the IMU reads
    ``gain`` times its relative acceleration on top of the rigid-body motion."""

    def __init__(self, f_hz, zeta, gain, direction, fs_hz):
        w = 2 * np.pi * f_hz
        d = np.asarray(direction, float)
        self.direction = d / np.linalg.norm(d)
        self.gain = gain
        # relative acceleration per base acceleration: -s^2 / (s^2 + 2 zeta w s + w^2)
        self.sos = signal.bilinear_zpk(*signal.tf2zpk([-1.0, 0.0, 0.0],
                                                      [1.0, 2 * zeta * w, w * w]),
                                       fs=fs_hz)
        self.sos = signal.zpk2sos(*self.sos)
        self.zi = np.zeros((self.sos.shape[0], 2))

    def apply_cabin(self, a_base_O: np.ndarray, cabin: np.ndarray) -> None:
        base = a_base_O @ self.direction
        rel, self.zi = signal.sosfilt(self.sos, base, zi=self.zi)
        cabin[:, 0:3] += self.gain * rel[:, None] * self.direction[None, :]


class SensorMisalignment:
    """The cabin IMU's axes rotated by (roll, pitch, yaw) against the frame's axes."""

    def __init__(self, rpy_rad):
        self.R = rpy_matrix(rpy_rad)

    def apply_cabin(self, cabin: np.ndarray) -> None:
        cabin[:, 0:3] = cabin[:, 0:3] @ self.R
        cabin[:, 3:6] = cabin[:, 3:6] @ self.R


class StreamDelay:
    """One stream's samples arrive ``delay_s`` late against their timestamps."""

    def __init__(self, stream: str, delay_s: float, fs_hz: float, width: int):
        self.stream = stream
        self.n = int(round(delay_s * fs_hz))
        self.buffer = None
        self.width = width

    def apply(self, data: np.ndarray) -> np.ndarray:
        if self.n == 0:
            return data
        if self.buffer is None:
            self.buffer = np.repeat(data[:1], self.n, axis=0)
        joined = np.vstack([self.buffer, data])
        self.buffer = joined[-self.n:]
        return joined[:len(data)]


class ForceRipple:
    """The PMLSM's force ripple, periodic in the stroke:
    f (1 + a sin(2 pi l / period + phase)); the phase is where the mover sits on the pole
    grid at zero stroke (strokes are sub-millimetre, so it sets most of the effect)."""

    def __init__(self, amplitude, period_m, phase_rad):
        self.amplitude = amplitude
        self.period_m = period_m
        self.phase_rad = phase_rad

    def applied(self, force: float, stroke_m: float) -> float:
        return force * (1.0 + self.amplitude * np.sin(2 * np.pi * stroke_m / self.period_m
                                                      + self.phase_rad))


class ActuatorLag:
    """The drive reports its force setpoint, but the force applied lags behind it by a
    first-order loop of ``bandwidth_hz`` (a slower current loop than assumed): the
    continuous lag 1 / (1 + s / w) of the setpoint taken as a first-order hold, exact at
    the samples (y_k = a y_(k-1) + g0 f_(k-1) + g1 (f_k - f_(k-1)), a = exp(-w h))."""

    def __init__(self, bandwidth_hz, fs_hz):
        wh = 2 * np.pi * bandwidth_hz / fs_hz
        self.a = np.exp(-wh)
        self.g0 = 1.0 - self.a
        self.g1 = 1.0 - self.g0 / wh
        self.state = np.zeros(2)
        self.last = np.zeros(2)

    def applied(self, i: int, force: float) -> float:
        self.state[i] = (self.a * self.state[i] + self.g0 * self.last[i]
                         + self.g1 * (force - self.last[i]))
        self.last[i] = force
        return float(self.state[i])


def set_bearing_effects(P: np.ndarray, effects: dict) -> None:
    """Switch the effects inside the mechanics on in a model's parameter array ``P``
    (the plant's free-sledge model; the twin never calls this). The bearing torque on
    each Cardan coordinate q_j of the frame (twin.model.multibody, Q of eq. 3) becomes
    -c_j q_j (1 + kappa_j q_j^2) - d_j q_j' - T_c,j tanh(q_j' / w):

    ``stiffness_nonlinearity``
        kappa_j = cubic_ratio_j / reference_rad^2: at |q_j| = reference_rad the spring's
        secant stiffness is (1 + cubic_ratio_j) c_j, its tangent stiffness
        (1 + 3 cubic_ratio_j) c_j; q_j is the Cardan angle itself, so a static preload
        (gravity holds beta_b near 0.8 mrad) moves the operating point too. A softening
        spring (cubic_ratio_j < 0) loses its tangent stiffness at
        |q_j| = reference_rad / sqrt(-3 cubic_ratio_j): keep the motion well inside.
    ``friction``
        T_c,j = torque_Nm_j, w = smoothing_rad_s (the tanh is within 1 % of the sign
        above 2.6 w).
    """
    nl = effects.get("stiffness_nonlinearity")
    if nl is not None:
        P[L.P_C3:L.P_C3 + 3] = np.asarray(nl["cubic_ratio"], float) / nl["reference_rad"] ** 2
    fr = effects.get("friction")
    if fr is not None:
        P[L.P_FRICTION_T:L.P_FRICTION_T + 3] = fr["torque_Nm"]
        P[L.P_FRICTION_W:L.P_FRICTION_W + 3] = fr["smoothing_rad_s"]


def build_effects(effects: dict, fs_hz: float) -> dict:
    """The effects that act on forces or sensor readings, by name (the bearing's act in
    the model: :func:`set_bearing_effects`)."""
    out = {}
    for name, p in effects.items():
        if name == "structural_mode":
            out[name] = StructuralMode(p["f_hz"], p["zeta"], p["gain"], p["direction"], fs_hz)
        elif name == "sensor_misalignment":
            out[name] = SensorMisalignment(p["rpy_rad"])
        elif name == "delay":
            out[name] = StreamDelay(p["stream"], p["delay_s"], fs_hz, 6)
        elif name == "force_ripple":
            out[name] = ForceRipple(p["amplitude"], p["period_m"], p["phase_rad"])
        elif name == "actuator_lag":
            out[name] = ActuatorLag(p["bandwidth_hz"], fs_hz)
    return out
