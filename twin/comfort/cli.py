"""``twin comfort FILE``: ride comfort report of a recording (table, --json, --plot)."""

from __future__ import annotations

import argparse

from twin.commands.common import help_text
from twin.errors import InputError

_OVERRIDES = (
    # option, config section, key, type, help
    ("--lowpass-hz", "motion", "lowpass_hz", float, "motion low-pass cut-off"),
    ("--threshold", "motion", "detection_threshold_mps2", float,
     "travel detection threshold, m/s^2"),
    ("--start-margin-s", "motion", "start_margin_s", float,
     "ride boundaries: travel start - S, stop + S"),
    ("--distance-margin-m", "motion", "distance_margin_m", float,
     "inner boundaries: start + M, stop - M"),
    ("--const-accel-fraction", "motion", "constant_acceleration_fraction", float,
     "constant-acceleration region: fraction of the maximum"),
    ("--const-velocity-fraction", "motion", "constant_velocity_fraction", float,
     "constant-velocity region: fraction of the maximum speed"),
    ("--window-x", "vibration", "window_x", str, "evaluation window of x"),
    ("--window-y", "vibration", "window_y", str, "evaluation window of y"),
    ("--window-z", "vibration", "window_z", str, "evaluation window of z"),
)


def register(subparsers) -> None:
    """Add the ``comfort`` command."""
    p = subparsers.add_parser(
        "comfort", help="ride comfort (ISO 2631-1, ISO 18738-1, VDI 2057) of a recording",
        **help_text("Ride comfort of a recording: ISO 2631-1 weighted vibration "
                    "(ISO 18738-1 max and A95 peak-to-peak per axis), motion values, "
                    "VDI 2057 weighted RMS.",
                    "twin comfort tests/data/eva625/2024F1447R01.txt",
                    "twin comfort tests/data/eva625/2024F1447R01.txt --json "
                    "--plot /tmp/comfort.png"))
    p.add_argument("file", help="recording: interchange CSV, plain t,ax,ay,az CSV or EVIMP1")
    p.add_argument("--format", choices=("csv", "evimp1", "plain"),
                   help="input format (default: from the first line)")
    p.add_argument("--units", default="m/s2", help="units of a plain CSV: m/s2, mg or g")
    p.add_argument("--remove-gravity", action="store_true",
                   help="subtract g from az of a plain CSV")
    p.add_argument("--resample", type=float, metavar="HZ",
                   help="interpolate irregular time onto HZ instead of refusing it")
    p.add_argument("--motion", choices=("auto", "require", "off"), default="auto",
                   help="motion values: when travel is found (auto), always (require), never")
    p.add_argument("--config", help="comfort TOML file (default config/comfort.toml)")
    for opt, _, key, kind, text in _OVERRIDES:
        p.add_argument(opt, type=kind, dest=key, help=text)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="write a PNG of the weighted signals")
    p.add_argument("--report", metavar="OUT.html",
                   help="write a printable ride report (one self-contained HTML file: the "
                        "ISO 18738-1 table, motion curves, weighted vibration)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``twin comfort``; bad input raises InputError (exit code 2 in twin.cli)."""
    from twin.comfort.config import load_config, validate_config
    from twin.comfort.report import analyse
    from twin.comfort.sources import read_cabin

    config = load_config(args.config)
    for _opt, section, key, _, _ in _OVERRIDES:
        value = getattr(args, key, None)
        if value is not None:
            config[section][key] = value
    config = validate_config(config, "command line options")
    if args.units not in ("m/s2", "mg", "g"):
        raise InputError(f"{args.file}: unknown units {args.units!r} (use m/s2, mg or g)")
    signals = read_cabin(args.file, config["input"], args.format, args.units,
                         args.remove_gravity, args.resample)
    report = analyse(signals, config, args.motion)
    if args.plot:
        from twin.comfort.plot import plot_report
        plot_report(report, args.plot)
    if args.report:
        from twin.comfort.html_report import write_report
        write_report(report, args.report)
    if args.json:
        from twin.cli import print_json
        print_json(report.to_dict())
    else:
        print(format_table(report))
    return 0


def format_table(report) -> str:
    """The report as a readable table."""
    d = report.to_dict()
    lines = [f"{d['source']}  ({d['format']}, {d['fs_hz']:g} Hz, {d['duration_s']:.2f} s"
             + (", resampled" if d["resampled"] else "") + ")",
             "",
             "vibration (ISO 18738-1, weighted)   max pk-pk   A95 pk-pk   RMS_w   window",
             "                                    m/s^2       m/s^2       m/s^2"]
    for axis in ("x", "y", "z"):
        a = d[axis]
        lines.append(f"  {axis} ({a['weighting']})                          "
                     f"{_f(a['max_pkpk'])}  {_f(a['a95_pkpk'])}  {_f(a['rms_w'])}  "
                     f"{a['window']} {_f(a['window_s'][0], 2)}..{_f(a['window_s'][1], 2)} s")
    lines += ["", "VDI 2057 band of RMS_w; rules of thumb (paper: A95 ~ 4 RMS, pk-pk ~ 8 RMS;"
              " estimates, not measurements)"]
    for axis in ("x", "y", "z"):
        a = d[axis]
        r = a["rule_of_thumb"]
        lines.append(f"  {axis}: {a['vdi2057_band']:<28} 4*RMS {_f(r['a95_pkpk_from_rms_x4'])}"
                     f"  8*RMS {_f(r['pkpk_from_rms_x8'])} m/s^2")
    lines.append("")
    m = d["motion"]
    if m is None:
        lines.append(f"motion: {d['motion_note']}")
    else:
        lines += ["motion (ISO 18738-1, 10 Hz low-pass)",
                  f"  direction {'up' if m['direction'] > 0 else 'down'}, travel "
                  f"{_f(m['travel_distance_m'], 3)} m in {_f(m['travel_time_s'], 3)} s",
                  f"  max acceleration  {_f(m['max_acceleration_mps2'])} m/s^2   "
                  f"A95 {_f(m['a95_acceleration_mps2'])} m/s^2",
                  f"  max deceleration  {_f(m['max_deceleration_mps2'])} m/s^2   "
                  f"A95 {_f(m['a95_deceleration_mps2'])} m/s^2",
                  f"  max jerk          {_f(m['max_jerk_mps3'])} m/s^3",
                  f"  max velocity      {_f(m['max_velocity_mps'])} m/s     "
                  f"V95 {_f(m['v95_mps'])} m/s",
                  "boundaries (s)"]
        for k, v in d["boundaries"].items():
            lines.append(f"  {k:<32} {_f(v, 3)}")
    return "\n".join(lines)


def _f(v, digits: int = 4) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"
