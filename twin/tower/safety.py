"""What the tower does with actuator commands: limits, standstill, watchdog, abort.

Commands arrive as batches of force setpoints (wire kind ``actuator_command``). A batch
is refused whole (counted and logged) when a setpoint exceeds the force limit, when its
slew rate exceeds what a sine at the frequency limit and the force limit can have
(2 pi f_max F_max), or while the car travels. Accepted setpoints play one per sample;
when none arrive for ``watchdog_s`` the force ramps to zero over ``ramp_s``. An abort
ramps to zero and refuses everything until a reset.
"""

from __future__ import annotations

import threading
from collections import deque

import numpy as np

from twin.bus.stream import DropLog


class CommandChannel:
    """Setpoints of one actuator, as the drive's command interface sees them."""

    def __init__(self, key: str, safety: dict, dt_s: float, drops: DropLog):
        self.key = key
        self.limit = safety["force_limit_N"]
        self.max_slew = 2 * np.pi * safety["frequency_limit_hz"] * safety["force_limit_N"]
        self.watchdog_samples = int(round(safety["watchdog_s"] / dt_s))
        self.ramp_samples = max(1, int(round(safety["ramp_s"] / dt_s)))
        self.standstill = safety["standstill_speed_m_s"]
        self.dt_s = dt_s
        self.drops = drops
        self.queue: deque[float] = deque()
        self.lock = threading.Lock()
        self.last = 0.0
        self.idle = 0
        self.aborted = False
        self.accepted_batches = 0

    def offer(self, setpoints: np.ndarray, speed_m_s: float) -> bool:
        """A command batch from the bus: queue it, or refuse it and say why."""
        if self.aborted:
            self.drops.add(self.key, "refused: aborted", "send a reset on the abort key")
            return False
        if abs(speed_m_s) > self.standstill:
            self.drops.add(self.key, "refused: car travels",
                           f"speed {speed_m_s:.3f} m/s > {self.standstill} m/s")
            return False
        peak = float(np.max(np.abs(setpoints)))
        if peak > self.limit:
            self.drops.add(self.key, "refused: force limit",
                           f"{peak:.1f} N > {self.limit:.1f} N")
            return False
        with self.lock:
            prev = self.queue[-1] if self.queue else self.last
        slew = np.abs(np.diff(np.concatenate([[prev], setpoints]))) / self.dt_s
        if float(np.max(slew)) > self.max_slew:
            self.drops.add(self.key, "refused: frequency limit",
                           f"slew {np.max(slew):.0f} N/s > {self.max_slew:.0f} N/s")
            return False
        with self.lock:
            self.queue.extend(float(f) for f in setpoints)
        self.accepted_batches += 1
        return True

    def abort(self) -> None:
        with self.lock:
            self.aborted = True
            self.queue.clear()

    def reset(self) -> None:
        with self.lock:
            self.aborted = False

    def next_setpoints(self, n: int) -> np.ndarray:
        """The next ``n`` setpoints; the watchdog and the abort ramp the force to zero."""
        out = np.empty(n)
        step = self.limit / self.ramp_samples
        with self.lock:
            for j in range(n):
                if self.queue and not self.aborted:
                    self.last = self.queue.popleft()
                    self.idle = 0
                else:
                    self.idle += 1
                    if self.aborted or self.idle > self.watchdog_samples:
                        self.last = float(np.sign(self.last) * max(abs(self.last) - step, 0.0))
                out[j] = self.last
        return out
