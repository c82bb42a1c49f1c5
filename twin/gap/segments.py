"""The experiments inside a recording, found from its inputs alone: rides (the car
travels), stepped-sine excitations at rest (which actuator, what amplitude), rest.

They are the units of the diagnosis's held-out check: a candidate effect is fitted on
some experiments and scored on another (an other actuator, amplitude or time span).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from twin.gap.data import GapData


@dataclass
class Segment:
    """Samples ``start:stop`` of one experiment."""

    kind: str  # "excitation", "ride" or "rest"
    start: int
    stop: int
    actuator: int = 0  # the exciting actuator (excitation only)
    amplitude_N: float = 0.0  # its peak force (excitation only)
    group: str = ""  # experiments of one group are one held-out unit

    @property
    def label(self) -> str:
        if self.kind == "excitation":
            return f"actuator {self.actuator} at {self.amplitude_N:.0f} N"
        return self.kind


def _runs(labels: np.ndarray):
    """(label, start, stop) of the runs of equal values."""
    edges = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [len(labels)]])
    return [(int(labels[a]), int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def find_segments(data: GapData, cfg: dict) -> list[Segment]:
    """Split a recording into experiments (``cfg``: the [segments] settings)."""
    fs = data.fs_hz
    win = max(1, int(round(cfg["window_s"] * fs)))
    riding = ndimage.maximum_filter1d(
        (np.abs(data.travel[:, 1]) > cfg["standstill_speed_m_s"]).astype(np.int8), win) > 0
    # the envelope: a moving maximum over twice the window bridges the ramps between
    # the steps of one experiment
    peak = ndimage.maximum_filter1d(np.abs(data.forces_N), 2 * win, axis=0)
    rms = np.sqrt(ndimage.uniform_filter1d(data.forces_N ** 2, win, axis=0))
    active = np.argmax(peak, axis=1)
    exciting = (peak.max(axis=1) >= cfg["min_force_N"]) & ~riding
    # amplitude classes on a log grid of ``amplitude_ratio``: one experiment each
    amp_class = np.round(np.log(np.maximum(peak.max(axis=1), 1e-9))
                         / np.log(cfg["amplitude_ratio"])).astype(int)
    code = np.where(riding, -1, np.where(exciting, 1 + active + 2 * (amp_class + 1000), 0))
    code = _merge_short(code, int(round(cfg["merge_gap_s"] * fs)))
    out: list[Segment] = []
    for c, a, b in _runs(code):
        if b - a < cfg["min_segment_s"] * fs:
            continue
        if c == -1:
            out.append(Segment("ride", a, b, group="rides"))
        elif c == 0:
            out.append(Segment("rest", a, b, group="rest"))
        else:
            act = 1 + int(np.argmax(rms[a:b].mean(axis=0)))
            amp = float(np.percentile(np.abs(data.forces_N[a:b, act - 1]), 99))
            out.append(Segment("excitation", a, b, act, amp))
    _group_excitations(out, cfg["amplitude_ratio"])
    return out


def _merge_short(code: np.ndarray, gap: int) -> np.ndarray:
    """Runs shorter than ``gap`` take the label before them (the ramps between steps,
    a stray threshold crossing), so an experiment is not cut into pieces."""
    code = code.copy()
    for _ in range(3):
        runs = _runs(code)
        changed = False
        for k, (_, a, b) in enumerate(runs):
            if b - a < gap and k > 0:
                code[a:b] = runs[k - 1][0]
                changed = True
        if not changed:
            break
    return code


def _group_excitations(segments: list[Segment], ratio: float) -> None:
    """Excitations of one actuator at amplitudes within ``ratio`` form one group."""
    groups: list[tuple[int, float, str]] = []
    for s in segments:
        if s.kind != "excitation":
            continue
        for act, amp, name in groups:
            if act == s.actuator and max(amp, s.amplitude_N) <= ratio * min(amp, s.amplitude_N):
                s.group = name
                break
        else:
            s.group = f"actuator {s.actuator} at {s.amplitude_N:.0f} N"
            groups.append((s.actuator, s.amplitude_N, s.group))


def held_out_groups(segments: list[Segment], n: int, start: int, folds: int = 2
                    ) -> list[np.ndarray]:
    """Boolean sample masks of the held-out units: the experiment groups (rest aside)
    dealt in turn to ``folds`` folds, so each fold holds other actuators, amplitudes or
    rides than the rest; a recording of one group is split into its two halves in
    time."""
    names = sorted({s.group for s in segments if s.kind != "rest"})
    masks = [np.zeros(n, dtype=bool) for _ in range(min(folds, len(names)))]
    for k, name in enumerate(names):
        for s in segments:
            if s.group == name:
                masks[k % len(masks)][max(s.start, start):min(s.stop, n)] = True
    masks = [m for m in masks if m.any()]
    if len(masks) == 1:
        idx = np.flatnonzero(masks[0])
        half = idx[len(idx) // 2]
        first = masks[0].copy()
        first[half:] = False
        masks = [first, masks[0] & ~first]
    elif not masks:
        m = np.zeros(n, dtype=bool)
        m[start:] = True
        half = start + (n - start) // 2
        masks = [m.copy(), m.copy()]
        masks[0][half:] = False
        masks[1][:half] = False
    return masks
