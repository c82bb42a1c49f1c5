"""``twin record``, ``twin replay`` and ``twin recording import|export|info``."""

from __future__ import annotations

import argparse
import sys

from twin.commands.common import add_json_option, help_text


def _bus_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hub", metavar="ENDPOINT", default=None,
                   help="zenoh hub endpoint (default: from the bus settings)")
    p.add_argument("--bus", metavar="TOML", default=None,
                   help="bus settings (default: config/bus.toml)")


def register(sub: argparse._SubParsersAction) -> None:
    from twin.record import recorder, replayer

    rec = sub.add_parser("record", help="record bus messages to an MCAP file", **help_text(
        "Record every valid batch on the key expressions to an MCAP file, byte for byte, "
        "until --duration or SIGINT/SIGTERM; invalid payloads are counted, not recorded. "
        "With nothing received after [bus] no_data_warning_s of config/cli.toml it warns "
        "on stderr.\n\n"
        "Exit status: 0 with data recorded, 1 when it ended having received nothing (the "
        "hub unreachable, or nobody publishing), 2 on bad input.",
        "twin emulate --duration 30 &   # the tower side, the hub",
        "twin record /tmp/run.mcap --duration 10"))
    rec.add_argument("out", metavar="OUT.mcap")
    rec.add_argument("--keys", nargs="+", default=["multi/**", "twin/**"],
                     metavar="KEYEXPR", help="key expressions (default: multi/** twin/**)")
    rec.add_argument("--duration", type=float, metavar="S", default=None,
                     help="stop after S seconds (default: on SIGINT/SIGTERM)")
    _bus_options(rec)
    add_json_option(rec)
    rec.set_defaults(func=recorder.run_cli)

    rep = sub.add_parser("replay", help="publish a recording with its original timing",
                         **help_text(
        "Publish the recorded batches of an MCAP file with their original timing (times "
        "--speed), as the tower would; it listens on the hub unless --join.",
        "twin replay /tmp/run.mcap --speed 2",
        "twin replay /tmp/run.mcap --passes 3 --keys 'multi/**' --json"))
    rep.add_argument("file", metavar="FILE.mcap")
    rep.add_argument("--speed", type=float, default=1.0, help="speed factor (default 1)")
    rep.add_argument("--loop", action="store_true", help="repeat until SIGINT/SIGTERM")
    rep.add_argument("--passes", type=int, default=None, metavar="N",
                     help="repeat N times (default 1)")
    rep.add_argument("--keys", nargs="+", default=None, metavar="KEYEXPR",
                     help="which recorded keys to publish (default: multi/**)")
    rep.add_argument("--join", action="store_true",
                     help="connect to the hub instead of listening on it (a tower runs)")
    rep.add_argument("--wait", type=float, default=5.0, metavar="S",
                     help="wait up to S s for subscribers before starting (default 5)")
    _bus_options(rep)
    add_json_option(rep)
    rep.set_defaults(func=replayer.run_cli)

    p = sub.add_parser("recording", help="MCAP recordings: import, export, info", **help_text(
        "MCAP recordings of the bus: from and to the CSV interchange format, and what one "
        "holds.",
        "twin recording info /tmp/run.mcap"))
    psub = p.add_subparsers(dest="recording_command", metavar="ACTION", required=True)
    imp = psub.add_parser("import", help="CSV interchange file -> MCAP recording",
                          **help_text(
        "Turn a CSV interchange file (from twin simulate, twin emulate --to-file or the "
        "tower) into an MCAP recording of one car's streams. The output's folder must "
        "exist.",
        "twin simulate --out /tmp/fig6_twin.csv --plant-out /tmp/fig6_plant.csv",
        "twin recording import /tmp/fig6_plant.csv /tmp/fig6.mcap"))
    imp.add_argument("csv", metavar="CSV")
    imp.add_argument("out", metavar="OUT.mcap")
    imp.add_argument("--tower", default=None, help="tower name (default: bus settings)")
    imp.add_argument("--car", default=None, help="car name (default: bus settings)")
    imp.add_argument("--bus", metavar="TOML", default=None)
    add_json_option(imp)
    imp.set_defaults(func=run_import)
    exp = psub.add_parser("export", help="MCAP recording -> CSV interchange file",
                          **help_text(
        "Write one car's streams of an MCAP recording as a CSV interchange file; an "
        "unfinished recording is exported as far as it was recovered. The output's folder "
        "must exist.",
        "twin recording export /tmp/fig6.mcap /tmp/fig6_back.csv"))
    exp.add_argument("mcap", metavar="MCAP")
    exp.add_argument("out", metavar="OUT.csv")
    exp.add_argument("--car", default=None, metavar="TOWER/CAR",
                     help="which car (needed when the recording has several)")
    exp.add_argument("--twin", action="store_true",
                     help="add the twin's predicted_* and residual_* cabin IMU columns "
                          "(the rows where the twin has outputs)")
    exp.add_argument("--health", action="store_true",
                     help="write the twin's health messages instead (t in Unix seconds, "
                          "one row per message)")
    add_json_option(exp)
    exp.set_defaults(func=run_export)
    info = psub.add_parser("info", help="channels, counts, time span, recovery", **help_text(
        "Channels, message counts and time span of an MCAP recording, and whether it was "
        "finished or recovered (how much was lost at the end).",
        "twin recording info /tmp/fig6.mcap --json"))
    info.add_argument("mcap", metavar="MCAP")
    add_json_option(info)
    info.set_defaults(func=run_info)


def _print(obj: dict, args, text: str) -> int:
    if args.json:
        from twin.cli import print_json
        print_json(obj)
    else:
        print(text)
    return 0


def run_import(args) -> int:
    from twin.bus.keys import CarKeys
    from twin.bus.session import load_bus_config
    from twin.record.csv_io import import_csv
    cfg = load_bus_config(args.bus)
    s = import_csv(args.csv, args.out, CarKeys(args.tower or cfg.tower, args.car or cfg.car))
    lines = [f"{s.out}: {s.samples} samples at {s.rate_hz:g} Hz from {s.source}"]
    lines += [f"  {k}: {n} messages" + (f" (zero: {', '.join(s.zero_filled[k])})"
                                         if k in s.zero_filled else "")
              for k, n in s.messages.items()]
    if s.ignored_columns:
        lines.append(f"  ignored columns: {', '.join(s.ignored_columns)}")
    return _print(s.as_dict(), args, "\n".join(lines))


def run_export(args) -> int:
    from twin.errors import InputError
    from twin.record.csv_io import export_csv, export_health
    if args.health and args.twin:
        raise InputError("--health and --twin: choose one (health rows are not samples)")
    s = export_health(args.mcap, args.out, args.car) if args.health else \
        export_csv(args.mcap, args.out, args.car, args.twin)
    if s.recovered:
        print(f"twin recording: {args.mcap}: unfinished file, exported what was recovered",
              file=sys.stderr)
    return _print(s.as_dict(), args, f"{s.out}: {s.rows} rows of {s.car}, columns "
                  f"{', '.join(s.columns)}" + (f"; skipped {', '.join(s.skipped_keys)}"
                                               if s.skipped_keys else ""))


def info_dict(rec) -> dict:
    chans = []
    counts = rec.counts()
    for c in rec.channels.values():
        times = [m.log_time_ns for m in rec.messages if m.key == c.key]
        chans.append({"key": c.key, "message_encoding": c.message_encoding,
                      "schema": c.schema_name, "metadata": c.metadata,
                      "messages": counts[c.key],
                      "first_log_time_ns": min(times) if times else None,
                      "last_log_time_ns": max(times) if times else None})
    lt = [m.log_time_ns for m in rec.messages]
    pt = [m.publish_time_ns for m in rec.messages]
    return {"file": rec.path, "format": rec.format, "size_bytes": rec.size_bytes,
            "chunks": rec.chunks, "messages": len(rec.messages),
            "mcap_messages": rec.mcap_messages, "channels": chans,
            "attachments": {name: media for name, (media, _) in rec.attachments.items()},
            "metadata": rec.metadata,
            "log_time_span_s": (max(lt) - min(lt)) * 1e-9 if lt else 0.0,
            "publish_time_span_s": (max(pt) - min(pt)) * 1e-9 if pt else 0.0,
            "recovered": rec.recovered, "lost_bytes": rec.lost_bytes,
            "torn_messages": rec.torn_messages}


def run_info(args) -> int:
    from twin.commands.common import table
    from twin.record.mcap_io import read_recording
    rec = read_recording(args.mcap)
    d = info_dict(rec)
    state = (f"UNFINISHED, recovered {d['chunks']} complete chunk(s); {d['lost_bytes']} "
             f"bytes lost at the end ({d['torn_messages']} messages seen in a torn chunk)"
             if rec.recovered else "finished")
    text = (f"{d['file']}: format {d['format']}, {d['messages']} bus messages "
            f"({d['mcap_messages']} MCAP messages) in {d['chunks']} chunks, "
            f"{d['size_bytes']} bytes, span {d['publish_time_span_s']:.3f} s (publish "
            f"time), {d['log_time_span_s']:.3f} s (log time); {state}"
            + "".join(f"\n  attachment {n} ({m})" for n, m in d["attachments"].items())
            + "\n"
            + table([[c["key"], c["schema"], c["messages"], c["message_encoding"]]
                     for c in d["channels"]], ["key", "schema", "messages", "encoding"]))
    return _print(d, args, text)
