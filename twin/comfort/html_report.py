"""A printable ride report: one self-contained HTML file (``twin comfort FILE --report``).

Inline CSS (A4, ``@media print``) and the plots as base64 PNG from matplotlib, so the
file opens and prints anywhere without the project. It holds the ISO 18738-1 table
(the values of ``twin comfort --json``, :meth:`ComfortReport.to_dict`, each cell
carrying its exact value in ``data-value`` and its key in ``data-key``), the motion
curves (position, speed, acceleration, jerk as :mod:`twin.comfort.motion` computes
them) and the weighted vibration per axis with the evaluation windows.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from twin.errors import InputError, output_path

_CSS = """
@page { size: A4; margin: 14mm 12mm; }
body { font: 10pt/1.35 "DejaVu Sans", Arial, sans-serif; color: #111; max-width: 186mm;
       margin: 0 auto; }
h1 { font-size: 15pt; margin: 0 0 2mm; } h2 { font-size: 12pt; margin: 5mm 0 2mm; }
p.meta { color: #444; margin: 0 0 3mm; }
table { border-collapse: collapse; width: 100%; margin-bottom: 3mm; }
th, td { border: 0.3mm solid #999; padding: 0.8mm 1.6mm; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #eee; }
img { width: 100%; height: auto; }
section { page-break-inside: avoid; break-inside: avoid; }
@media print { body { max-width: none; } h2 { page-break-after: avoid; }
               th { background: #eee !important; -webkit-print-color-adjust: exact;
                    print-color-adjust: exact; } }
"""

_AXIS_ROWS = (("max_pkpk", "max peak-to-peak", "m/s²"), ("a95_pkpk", "A95 peak-to-peak", "m/s²"),
              ("rms_w", "weighted RMS", "m/s²"), ("n_pkpk", "peak-to-peak values", "–"))
_MOTION_ROWS = (("max_acceleration_mps2", "max acceleration", "m/s²"),
                ("a95_acceleration_mps2", "A95 acceleration", "m/s²"),
                ("max_deceleration_mps2", "max deceleration", "m/s²"),
                ("a95_deceleration_mps2", "A95 deceleration", "m/s²"),
                ("max_jerk_mps3", "max jerk", "m/s³"),
                ("max_velocity_mps", "max velocity", "m/s"), ("v95_mps", "V95", "m/s"),
                ("travel_distance_m", "travel distance", "m"),
                ("travel_time_s", "travel time", "s"))


def write_report(report, path: str | Path) -> Path:
    """Write the ride report of ``report`` (a :class:`ComfortReport`) as ``path``.

    Raises
    ------
    InputError
        When the folder of ``path`` does not exist or the file cannot be written.
    """
    path = output_path(path)
    text = render(report)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot write the report ({exc.strerror})") from None
    return path


def render(report) -> str:
    """The whole HTML document of ``report``."""
    d = report.to_dict()
    parts = [f"<h1>Ride report: {_e(Path(d['source']).name)}</h1>",
             f"<p class=meta>{_e(d['source'])} · {_e(d['format'])} · {d['fs_hz']:g} Hz · "
             f"{d['duration_s']:.2f} s{' · resampled' if d['resampled'] else ''} · "
             f"{_e(d['motion_note'])}</p>",
             "<section><h2>Vibration (ISO 18738-1, ISO 2631-1 weighted)</h2>",
             _vibration_table(d), "</section>"]
    if d["motion"] is not None:
        parts += ["<section><h2>Motion (ISO 18738-1, 10 Hz low-pass)</h2>",
                  _table(("value", "unit"),
                         [(label, [_cell(f"motion.{k}", d["motion"][k]), _e(unit)])
                          for k, label, unit in _MOTION_ROWS]),
                  f"<p class=meta>direction: {'up' if d['motion']['direction'] > 0 else 'down'}"
                  "</p></section>",
                  "<section><h2>Boundaries</h2>",
                  _table(("time (s)",), [(k, [_cell(f"boundaries.{k}", v)])
                                         for k, v in d["boundaries"].items()]),
                  "</section>",
                  "<section><h2>Motion curves</h2>", _img(_motion_png(report),
                                                          "position, speed, acceleration, jerk"),
                  "</section>"]
    parts += ["<section><h2>Weighted vibration per axis</h2>",
              _img(_vibration_png(report), "weighted x, y, z with evaluation windows"),
              "</section>"]
    body = "\n".join(parts)
    return (f"<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8>"
            f"<title>Ride report {_e(Path(d['source']).name)}</title>"
            f"<style>{_CSS}</style></head><body>\n{body}\n</body></html>\n")


def _vibration_table(d: dict) -> str:
    rows = []
    for key, label, unit in _AXIS_ROWS:
        rows.append((f"{label} ({unit})", [_cell(f"{a}.{key}", d[a][key]) for a in "xyz"]))
    rows.append(("weighting", [_e(d[a]["weighting"]) for a in "xyz"]))
    rows.append(("window", [_e(d[a]["window"]) for a in "xyz"]))
    rows.append(("window (s)", [f"{_cell(f'{a}.window_s.0', d[a]['window_s'][0], 3)} … "
                                f"{_cell(f'{a}.window_s.1', d[a]['window_s'][1], 3)}"
                                for a in "xyz"]))
    rows.append(("VDI 2057", [_e(d[a]["vdi2057_band"]) for a in "xyz"]))
    return _table(("x", "y", "z"), rows)


def _table(header, rows) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in ("", *header))
    body = "".join(f"<tr><th>{_e(label)}</th>{''.join(_td(c) for c in cells)}</tr>"
                   for label, cells in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _td(content: str) -> str:
    if content.startswith("<span data-key"):
        return f"<td class=num>{content}</td>"
    return f"<td>{content}</td>"


def _cell(key: str, value, digits: int = 4) -> str:
    """A number with its exact value (``repr``) and key for readers of the file."""
    if value is None:
        return f'<span data-key="{_e(key)}" data-value="null">n/a</span>'
    text = str(value) if isinstance(value, int) else f"{value:.{digits}f}"
    return f'<span data-key="{_e(key)}" data-value="{value!r}">{text}</span>'


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _figure(rows: int):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(7.3, 1.75 * rows))
    return plt, fig, axes


def _png(plt, fig) -> bytes:
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=150)
    plt.close(fig)
    return buf.getvalue()


def _motion_png(report) -> bytes:
    """Position, speed, acceleration and jerk (in the travel direction) with the travel."""
    m = report.motion
    t = report.t0_s + np.arange(m.acceleration_mps2.size) / report.fs_hz
    sign = m.motion.direction
    curves = ((sign * m.distance_m, "position, m"), (sign * m.velocity_mps, "speed, m/s"),
              (m.acceleration_mps2, "acceleration, m/s²"), (m.jerk_mps3, "jerk, m/s³"))
    plt, fig, axes = _figure(len(curves))
    b = m.boundaries
    for ax, (y, label) in zip(axes, curves, strict=True):
        ax.plot(t, y, lw=0.7, color="C0")
        ax.axvspan(b.ride_start_s, b.ride_stop_s, color="0.92", zorder=0)
        for tb in (b.travel_start_s, b.travel_stop_s):
            ax.axvline(tb, color="k", lw=0.6)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("t, s", fontsize=8)
    return _png(plt, fig)


def _vibration_png(report) -> bytes:
    """Weighted x, y, z with each evaluation window and the +-A95/2 lines."""
    t = report.t0_s + np.arange(len(report.weighted["z"])) / report.fs_hz
    plt, fig, axes = _figure(3)
    for ax, axis in zip(axes, ("x", "y", "z"), strict=True):
        a = report.axes[axis]
        ax.plot(t, report.weighted[axis], lw=0.5, color="C0")
        ax.axvspan(*a.window_s, color="0.92", zorder=0)
        half = a.vibration.a95_pkpk / 2
        if np.isfinite(half):
            for s in (1, -1):
                ax.axhline(s * half, color="C3", ls="--", lw=0.7)
        ax.set_ylabel(f"{axis} ({a.weighting}), m/s²", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("t, s", fontsize=8)
    return _png(plt, fig)
