"""The scenario's own excitation: a stepped sine on one actuator while the car stands."""

from __future__ import annotations

import numpy as np


class ScenarioExcitation:
    """Stepped sine during standstill phases; zero while travelling."""

    def __init__(self, exc: dict, standstill_speed_m_s: float):
        self.actuator = exc["actuator"]
        self.amplitude = exc["amplitude_N"]
        self.freqs = [float(f) for f in exc["frequencies_hz"]]
        self.step_s = exc["step_s"]
        self.start_s = exc["start_s"]
        self.standstill = standstill_speed_m_s
        self._env = 0.0

    def forces(self, t_s: np.ndarray, speed_m_s: np.ndarray, dt_s: float) -> np.ndarray:
        f = np.zeros((len(t_s), 2))
        if not self.freqs or self.amplitude == 0:
            return f
        tau = t_s - self.start_s
        idx = np.floor(tau / self.step_s).astype(int) % len(self.freqs)
        freq = np.asarray(self.freqs)[idx]
        local = np.mod(tau, self.step_s)
        # raised-cosine in and out of every step, and an envelope that fades while
        # the car travels (the drives refuse excitation during rides)
        ramp = np.clip(np.minimum(local, self.step_s - local) / min(0.2, self.step_s / 4),
                       0, 1)
        shape = 0.5 - 0.5 * np.cos(np.pi * ramp)
        env = np.empty(len(t_s))
        rate = dt_s / 0.5
        for j, v in enumerate(speed_m_s):
            target = 1.0 if abs(v) <= self.standstill else 0.0
            self._env += np.clip(target - self._env, -rate, rate)
            env[j] = self._env
        f[:, self.actuator - 1] = (self.amplitude * env * shape * (tau >= 0)
                                   * np.sin(2 * np.pi * freq * local))
        return f
