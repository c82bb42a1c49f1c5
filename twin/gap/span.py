"""The span of a long recording the candidates are fitted on.

A test-tower recording may run a quarter of an hour with the same experiments again and
again; the fits need each experiment once. The diagnosis fits and holds out on the
``[analysis] fit_span_s`` that hold the most experiment groups (the earliest of equals),
then carries the fitted effects over the whole recording, whose other samples the fits
never saw.
"""

from __future__ import annotations

from twin.gap.problem import Problem
from twin.gap.replay import TwinReplay
from twin.sim.sledge_motion import LOOKAHEAD


def fit_span(prob: Problem) -> tuple[int, int] | None:
    """Samples ``(a, b)`` to fit on, or None when the whole recording is short enough
    (under ``fit_span_s`` times ``fit_span_ratio``)."""
    an = prob.settings["analysis"]
    span = int(round(an["fit_span_s"] * prob.fs_hz))
    if prob.n <= span * an["fit_span_ratio"]:
        return None
    runs = [s for s in prob.segments if s.kind != "rest"]
    best = None
    for first in runs:
        a = max(first.start - prob.start, 0)
        b = min(a + span, prob.n)
        inside = [s for s in runs if s.start >= a + prob.start and s.stop <= b]
        key = (len({s.group for s in inside}), sum(s.stop - s.start for s in inside))
        if best is None or key > best[0]:
            best = (key, a, b)
    return None if best is None else (best[1], best[2])


def sliced(prob: Problem, a: int, b: int) -> Problem:
    """The problem of samples ``a:b`` (the twin's run sliced, not run again)."""
    run = prob.run
    part = TwinReplay(run.U[a:b], run.Y[a:b], run.measured[a:b])
    return Problem(prob.data.slice(a, b + LOOKAHEAD), prob.params, prob.settings, run=part)
