"""Rail unevenness: random profiles along the shaft, seen by each guide roller."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from twin.model import layout as L

GRID_M = 1e-3


class RailProfiles:
    """Three profiles (left rail in x, right rail in x, lateral in y) of a given rms and
    correlation length, sampled every millimetre over the shaft."""

    def __init__(self, roughness_m: float, correlation_length_m: float, length_m: float,
                 rng: np.random.Generator):
        n = int(length_m / GRID_M) + 1
        self.s = np.arange(n) * GRID_M
        sigma = correlation_length_m / GRID_M
        prof = []
        for _ in range(3):
            p = ndimage.gaussian_filter1d(rng.standard_normal(n), sigma, mode="wrap")
            p -= p.mean()
            std = p.std()
            prof.append(p * (roughness_m / std) if std > 0 and roughness_m > 0 else p * 0)
        self.profiles = np.array(prof)
        self.slopes = np.gradient(self.profiles, GRID_M, axis=1)
        self.length_m = length_m

    def at_rollers(self, P: np.ndarray, s_m: np.ndarray, v_m_s: np.ndarray):
        """Offsets (m) and rates (m/s) at the six rollers: arrays (n, 6)."""
        n = len(s_m)
        off = np.zeros((n, L.N_ROLLERS))
        rate = np.zeros((n, L.N_ROLLERS))
        for j in range(L.N_ROLLERS):
            base = L.P_ROLLERS + 6 * j
            y, z = P[base + 1], P[base + 2]
            normal_x = P[base + 3] > 0.5
            which = (0 if y < 0 else 1) if normal_x else 2
            pos = np.mod(s_m + z, self.length_m)
            off[:, j] = np.interp(pos, self.s, self.profiles[which])
            rate[:, j] = np.interp(pos, self.s, self.slopes[which]) * v_m_s
        return off, rate
