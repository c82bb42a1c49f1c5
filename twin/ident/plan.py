"""The stepped-sine excitation plan (paper, section 4) as data a simulator or the tower plays.

Each step is: a raised-cosine ramp in, a hold at full amplitude (settling, then an
integer number of periods to measure, then spare guard periods), a raised-cosine ramp
out. The settle time comes from the slowest-decaying mode of the linear model (eq. 5):
``settle_time_constants`` times its time constant 1 / (zeta omega).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from twin.errors import InputError


@dataclass(frozen=True)
class Step:
    f_hz: float
    amplitude_N: float
    ramp_s: float
    settle_s: float
    n_periods: int      # periods meant for the measurement window
    guard_periods: int  # spare periods before the ramp-down

    @property
    def hold_s(self) -> float:
        # one spare period more: the detector's steady part starts at the first full period
        return self.settle_s + (self.n_periods + self.guard_periods + 1) / self.f_hz

    @property
    def duration_s(self) -> float:
        return 2 * self.ramp_s + self.hold_s


@dataclass(frozen=True)
class Plan:
    """A stepped-sine plan: its steps in order (JSON-able through :meth:`to_dict`)."""

    steps: tuple[Step, ...]

    @property
    def f_hz(self) -> np.ndarray:
        return np.array([s.f_hz for s in self.steps])

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.steps)

    def to_dict(self) -> dict:
        return {"steps": [asdict(s) for s in self.steps], "duration_s": self.duration_s}

    @classmethod
    def from_dict(cls, d: dict) -> Plan:
        try:
            return cls(tuple(Step(**s) for s in d["steps"]))
        except (KeyError, TypeError) as exc:
            raise InputError(f"plan: not a plan dictionary ({exc})") from None

    def to_signal(self, fs_hz: float, oversample: int = 1):
        """Sample the plan.

        With ``oversample`` N > 1 the plan is sampled N times finer, every step keeping
        N times the samples it has at ``fs_hz``, so that every N-th sample (from the
        first) is exactly the sample at ``fs_hz``.

        Returns
        -------
        t_s : ndarray
        force_N : ndarray
            Every step starts at zero phase and zero amplitude; one leading zero sample.
        step_index : ndarray of int
            The step of each sample; -1 on the leading sample.
        """
        parts, index = [np.zeros(1)], [np.full(1, -1)]
        rate = fs_hz * oversample
        for k, s in enumerate(self.steps):
            n = int(round(s.duration_s * fs_hz)) * oversample
            tau = np.arange(1, n + 1) / rate
            parts.append(s.amplitude_N * _envelope(tau, s.ramp_s, s.duration_s)
                         * np.sin(2 * np.pi * s.f_hz * tau))
            index.append(np.full(n, k))
        force = np.concatenate(parts)
        return np.arange(len(force)) / rate, force, np.concatenate(index)


def _envelope(tau: np.ndarray, ramp_s: float, duration_s: float) -> np.ndarray:
    """Raised-cosine ramp in and out, 1 in between; smooth, so few transients."""
    env = np.ones_like(tau)
    if ramp_s > 0:
        rise = np.clip(tau / ramp_s, 0, 1)
        fall = np.clip((duration_s - tau) / ramp_s, 0, 1)
        env = (0.5 - 0.5 * np.cos(np.pi * rise)) * (0.5 - 0.5 * np.cos(np.pi * fall))
    return env


def slowest_time_constant_s(modes) -> float:
    """max 1 / (zeta omega) over the modes (objects with ``f_hz`` and ``zeta``)."""
    return max(1.0 / (m.zeta * 2 * np.pi * m.f_hz) for m in modes)


def make_plan(plan_cfg: dict, settle_s: float) -> Plan:
    """The plan of ``config/ident.toml`` [plan] with a given settle time per step.

    The number of periods per window is ``max(min_periods, ceil(min_window_s f))``.
    """
    f0, f1, df = plan_cfg["f_start_hz"], plan_cfg["f_stop_hz"], plan_cfg["f_step_hz"]
    n = int(math.floor((f1 - f0) / df + 1e-9)) + 1
    if f1 >= plan_cfg["fs_hz"] / 4:
        raise InputError(f"plan: f_stop_hz {f1} must stay below fs/4 = {plan_cfg['fs_hz'] / 4}")
    steps = []
    for f in f0 + df * np.arange(n):
        periods = max(plan_cfg["min_periods"], math.ceil(plan_cfg["min_window_s"] * f - 1e-9))
        steps.append(Step(float(f), plan_cfg["amplitude_N"], plan_cfg["ramp_s"], settle_s,
                          int(periods), plan_cfg["guard_periods"]))
    return Plan(tuple(steps))


def plan_for_model(plan_cfg: dict, linear_model, min_settle_s: float | str = 0.0) -> Plan:
    """The plan with the settle time from a linear model's slowest mode (eq. 5), at least
    ``min_settle_s`` (the detector's settle skip, so its window stays settled; "auto",
    the detector's default, asks nothing more)."""
    tau = slowest_time_constant_s(linear_model.modes())
    floor = 0.0 if min_settle_s == "auto" else float(min_settle_s)
    settle = max(plan_cfg["settle_time_constants"] * tau, floor)
    return make_plan(plan_cfg, math.ceil(settle * 10) / 10)
