"""What a live identification run plays: its stepped-sine plan (:mod:`twin.ident.plan`)
laid out as setpoints on the sensor clock, step by step, with where the tower played
each step as the run learns it."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from twin.ident.plan import Plan, make_plan, slowest_time_constant_s


def live_plan(frequencies_hz, amplitude_N: float, params, ident_cfg: dict) -> Plan:
    """The plan of a live run: the requested frequencies in the order given, each step by
    :func:`twin.ident.plan.make_plan`'s rules (config/ident.toml [plan]) at
    ``amplitude_N``, with a settle time of ``settle_time_constants`` decay times of the
    slowest mode of ``params`` (eq. 5, linearized), at least [detect] ``settle_s``, as
    ``twin ident synth`` does; rounded up to 0.1 s."""
    from twin.model.car import CarModel
    from twin.model.linear import linearize

    plan_cfg = dict(ident_cfg["plan"], amplitude_N=amplitude_N)
    tau = slowest_time_constant_s(linearize(CarModel(params)).modes())
    floor = ident_cfg["detect"]["settle_s"]  # seconds, or "auto": the plan's own
    settle = plan_cfg["settle_time_constants"] * tau
    if not isinstance(floor, str):
        settle = max(settle, floor)
    settle = math.ceil(settle * 10) / 10
    steps = []
    for f in frequencies_hz:  # make_plan's rules, one frequency at a time
        one = dict(plan_cfg, f_start_hz=f, f_stop_hz=f, f_step_hz=1.0)
        steps.extend(make_plan(one, settle).steps)
    return Plan(tuple(steps))


@dataclass
class Entry:
    """One step as played: its place in the timeline and where the tower played it."""

    step: int                  # index into Timeline.steps
    start: int                 # timeline position of its leading zero sample
    end: int                   # one past its last sample
    loud: int                  # first position with |setpoint| above a tenth of the amplitude
    hold: tuple[int, int]      # positions of the full-amplitude hold
    k0: int | None = None      # sensor index of timeline position 0 while it played
    checked: bool = False
    disturbed: str | None = None


class Timeline:
    """The setpoints of a live run, ``cmd`` (n, 2) newtons: each actuator's plan in turn
    (the other at zero), step by step, each step with its leading zero; disturbed steps
    appended again by :meth:`replay`."""

    def __init__(self, plan: Plan, actuators: tuple[int, ...], fs: float):
        self.fs = fs
        self.steps = [(a, st) for a in actuators for st in plan.steps]
        self.segments = []
        for a, st in self.steps:
            _, force, _ = Plan((st,)).to_signal(fs)
            seg = np.zeros((len(force), 2))
            seg[:, a - 1] = force
            self.segments.append(seg)
        self.entries: list[Entry] = []
        pos = 0
        for j, seg in enumerate(self.segments):
            self.entries.append(self._entry(j, pos))
            pos += len(seg)
        self.cmd = np.concatenate(self.segments)
        self._starts = [e.start for e in self.entries]

    def _entry(self, j: int, start: int) -> Entry:
        a, st = self.steps[j]
        seg = self.segments[j]
        loud = start + int(np.argmax(np.abs(seg[:, a - 1]) > 0.1 * st.amplitude_N))
        ramp = int(round(st.ramp_s * self.fs))
        return Entry(j, start, start + len(seg), loud,
                     (start + 1 + ramp, start + len(seg) - ramp))

    def replay(self, j: int) -> None:
        """Play step ``j`` again at the end."""
        entry = self._entry(j, len(self.cmd))
        self.cmd = np.concatenate([self.cmd, self.segments[j]])
        self.entries.append(entry)
        self._starts.append(entry.start)

    def entry_at(self, pos: int) -> Entry:
        """The entry that timeline position ``pos`` belongs to."""
        return self.entries[max(bisect.bisect_right(self._starts, pos) - 1, 0)]

    def times_disturbed(self, j: int) -> int:
        return sum(1 for x in self.entries if x.step == j and x.disturbed)
