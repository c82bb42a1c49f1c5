"""What the tower's sensors make of the true motion: noise, bias, quantization, clock."""

from __future__ import annotations

import numpy as np


class ImuModel:
    """A 6-axis IMU: true specific force and rate -> bias + white noise, quantized."""

    def __init__(self, sensors: dict, rng: np.random.Generator):
        self.noise = np.array([sensors["accel_noise_m_s2"]] * 3 + [sensors["gyro_noise_rad_s"]] * 3)
        self.bias = np.array(sensors["accel_bias_m_s2"] + sensors["gyro_bias_rad_s"])
        self.lsb = np.array([sensors["accel_lsb_m_s2"]] * 3 + [sensors["gyro_lsb_rad_s"]] * 3)
        self.rng = rng

    def measure(self, true: np.ndarray) -> np.ndarray:
        x = true + self.bias + self.noise * self.rng.standard_normal(true.shape)
        lsb = np.where(self.lsb > 0, self.lsb, 1.0)
        return np.where(self.lsb > 0, np.round(x / lsb) * lsb, x)


class SensorClock:
    """The data-acquisition clock: offset and drift against the host's time."""

    def __init__(self, offset_s: float, drift_ppm: float):
        self.offset_s = offset_s
        self.scale = 1.0 + drift_ppm * 1e-6

    def ns(self, t_host_s: float) -> int:
        return int(round((t_host_s * self.scale + self.offset_s) * 1e9))

    def dt_ns(self, dt_s: float) -> int:
        return int(round(dt_s * self.scale * 1e9))
