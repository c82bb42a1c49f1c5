"""The scenario's own excitation: a stepped sine on the actuators while the car stands.

The steps run through ``frequencies_hz`` once per block of the ``program``, each block
on its own actuator at its own amplitude (different experiments within one recording),
from ``start_s`` to ``stop_s``.
"""

from __future__ import annotations

import numpy as np


class ScenarioExcitation:
    """Stepped sine during standstill phases; zero while travelling."""

    def __init__(self, exc: dict, standstill_speed_m_s: float):
        self.program = [(int(a), float(amp)) for a, amp in exc["program"]] or \
            [(exc["actuator"], exc["amplitude_N"])]
        self.stop_s = exc["stop_s"]
        self.freqs = [float(f) for f in exc["frequencies_hz"]]
        self.step_s = exc["step_s"]
        self.start_s = exc["start_s"]
        self.standstill = standstill_speed_m_s
        self._env = 0.0

    def forces(self, t_s: np.ndarray, speed_m_s: np.ndarray, dt_s: float) -> np.ndarray:
        f = np.zeros((len(t_s), 2))
        if not self.freqs or all(amp == 0 for _, amp in self.program):
            return f
        tau = t_s - self.start_s
        step = np.floor(tau / self.step_s).astype(int)
        idx = step % len(self.freqs)
        block = (step // len(self.freqs)) % len(self.program)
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
        wave = env * shape * ((tau >= 0) & (t_s < self.stop_s)) \
            * np.sin(2 * np.pi * freq * local)
        for k, (actuator, amplitude) in enumerate(self.program):
            mine = block == k
            f[mine, actuator - 1] = amplitude * wave[mine]
        return f
