"""What an identification run (:mod:`twin.server.ident_runs`) hands to the core: the
responses with the sledge IMU, the live run's own check of the idle actuator, and the
verdict on the fit (:mod:`twin.ident.usability`).

The idle actuator of a live run
-------------------------------
A live run commands the idle actuator zero for the whole step, and the tower plays what
it is sent (the run checks that the driven one follows). The idle drive's measured force
is then its own loop's answer to the motion: its current loop fights the back-EMF of the
stroke rate, a force at the step's frequency that grows near the modes (the emulator's
reaches 5 % of the driven force at 11 Hz, near the second and third modes), not a second
excitation. The detection's rule for recordings (the idle RMS at most
``other_actuator_max_ratio`` of the active one) cannot tell the two apart and refused
such steps. Here the loop's answer, the least-squares sine of the step's frequency and
its harmonics, is taken out first; what is left is what the idle actuator does besides
(someone else commanding it, a drive fault), and that must stay within the ratio.
"""

from __future__ import annotations

import inspect

import numpy as np

from twin.errors import InputError

IDLE_LIMIT_KEYS = ("other_actuator_max_ratio", "idle_fundamental_max_ratio")  # [detect]
SLEDGE_COLUMNS = tuple(f"sledge_{c}" for c in ("ax", "ay", "az", "gx", "gy", "gz"))


def estimate_accepts_sledge() -> bool:
    from twin.ident.correlation import estimate
    return "sledge" in inspect.signature(estimate).parameters


def estimate(f1, f2, Y, fs_hz: float, detect_cfg: dict, where: str, windows=None,
             sledge=None, idle_checked: bool = False):
    """:func:`twin.ident.correlation.estimate`, with the sledge IMU (n, 6) when given and
    the core takes it; ``idle_checked``: the caller has checked the idle actuator itself
    (:func:`check_idle`), so the recordings' limits on it are not applied again."""
    from twin.ident.correlation import estimate as core

    cfg = dict(detect_cfg)
    if idle_checked:  # the live run's idle actuator was commanded zero: no limit on its
        # loop's answer at the step's frequency either
        for key in IDLE_LIMIT_KEYS:
            if key in cfg:
                cfg[key] = float("inf")
    kwargs = {}
    if sledge is not None and estimate_accepts_sledge():
        kwargs["sledge"] = sledge
    return core(f1, f2, Y, fs_hz, cfg, where, windows, **kwargs)


def idle_remainder(idle: np.ndarray, fs_hz: float, f_hz: float) -> tuple[float, float]:
    """(RMS of the idle force's answer at f, 2f, 3f; RMS of what is left besides)."""
    n = len(idle)
    wt = 2 * np.pi * f_hz * np.arange(n) / fs_hz
    X = np.column_stack([np.ones(n)] + [g(k * wt) for k in (1, 2, 3) for g in (np.cos, np.sin)])
    coef, *_ = np.linalg.lstsq(X, idle, rcond=None)
    answer = X[:, 1:] @ coef[1:]
    rest = idle - X @ coef
    return float(np.sqrt(np.mean(answer ** 2))), float(np.sqrt(np.mean(rest ** 2)))


def check_idle(windows, forces, fs_hz: float, max_ratio: float, where: str) -> list[dict]:
    """The idle actuator of every window (see the module doc); its figures per window.

    Raises :class:`InputError` naming the step when the idle force holds more than
    ``max_ratio`` of the driven force's RMS apart from its loop's answer at the step's
    frequency.
    """
    out = []
    for w in windows:
        on = np.asarray(forces[w.actuator - 1][w.start:w.stop], float)
        idle = np.asarray(forces[2 - w.actuator][w.start:w.stop], float)
        r_on = float(np.sqrt(np.mean(on ** 2)))
        answer, rest = idle_remainder(idle, fs_hz, w.f_hz)
        out.append({"actuator": w.actuator, "f_hz": w.f_hz, "idle_answer_rel":
                    round(answer / r_on, 5), "idle_rest_rel": round(rest / r_on, 5)})
        if rest > max_ratio * r_on:
            raise InputError(
                f"{where}: actuator {3 - w.actuator}, commanded zero during the "
                f"{w.f_hz:.4g} Hz step of actuator {w.actuator}, measured {rest:.3g} N RMS "
                f"besides its loop's answer to the motion ({answer:.3g} N RMS at the step's "
                f"frequency), more than {max_ratio:.0%} of the driven {r_on:.3g} N RMS: is "
                "someone else commanding it?")
    return out


def recording_sledge(columns: dict) -> np.ndarray | None:
    """The sledge IMU (n, 6) of a recording's columns, or None unless all six are there
    and finite."""
    if not all(c in columns for c in SLEDGE_COLUMNS):
        return None
    S = np.column_stack([np.asarray(columns[c], float) for c in SLEDGE_COLUMNS])
    return S if np.isfinite(S).all() else None
