"""CSV interchange (twin.interchange) <-> MCAP recordings of wire batches.

Import turns a CSV recording into the streams the tower publishes, on the keys of one
car, in batches of :data:`BATCH_SAMPLES` samples like the tower's bridge:

=================================  =============================  ======================
CSV columns                        key                            kind, channels
=================================  =============================  ======================
``cabin_ax .. cabin_gz``           ``multi/T/C/imu/cabin``        imu
``sledge_ax .. sledge_gz``         ``multi/T/C/imu/sledge``       imu
``f1``, ``i1`` (``f2``, ``i2``)    ``multi/T/C/actuator/1/state`` actuator_state: force
                                   (``.../2/state``)              = f, i_q = i, rest 0
``s``, ``v``, ``a``                ``multi/T/C/travel``           travel
=================================  =============================  ======================

A stream is written when any of its columns is present; its missing channels are
filled with 0 and listed in the summary (``zero_filled``): the interchange format has
no i_d, u_q, u_d, and an IMU or travel stream may come with only some columns. The
sample times must be regular (the bus carries t0 and one interval per batch). Batch k
starts at sample 10 k. The recording's Unix times (:mod:`twin.record.mcap_write`) put
the file's first sample at the moment of the import, every stream on the same offset.

Export writes the tower streams of one car back to interchange columns, aligned on
sample times: the rows are the sample times of the first stream present (cabin IMU,
sledge IMU, actuators, travel), and every other stream contributes the sample nearest
in time, within half an interval; rows where a stream has no such sample are left out.
All exported streams must run at the same rate. A car whose gateway sent one car frame a
block (``multi/T/C/frame``, :data:`twin.bus.wire.CAR_FRAME`) exports the same columns
from it.

``twin=True`` adds the twin's outputs for the cabin IMU, ``predicted_ax .. _gz`` and
``residual_ax .. _gz`` (columns outside the interchange list, kept by its readers), on
the rows where the twin has them. :func:`export_health` writes the twin's health
messages as a CSV of their numbers, one row per message, time ``t`` in Unix seconds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin import interchange
from twin.bus import wire
from twin.bus.keys import CarKeys, parse_sensor_key
from twin.errors import InputError
from twin.record import health, mcap_io

BATCH_SAMPLES = 10
IMU = wire.KIND_BY_NAME["imu"]
STATE = wire.KIND_BY_NAME["actuator_state"]
TRAVEL = wire.KIND_BY_NAME["travel"]
RESIDUAL = wire.KIND_BY_NAME["residual"]


def _streams(car: CarKeys) -> list[tuple[str, wire.Kind, dict[str, str]]]:
    """(key, kind, {kind channel: CSV column}) of every stream the CSV can fill."""
    out = [(car.imu(where), IMU, {c: f"{where}_{c}" for c in IMU.channels})
           for where in ("cabin", "sledge")]
    out += [(car.actuator_state(i), STATE, {"force": f"f{i}", "i_q": f"i{i}"})
            for i in (1, 2)]
    out.append((car.travel, TRAVEL, {c: c for c in TRAVEL.channels}))
    return out


def _frame_stream(car: CarKeys) -> tuple[str, wire.Kind, dict[str, str]]:
    """(key, kind, {channel: CSV column}) of the car's frames, which carry the channels
    of :func:`_streams`, each named ``<stream>_<channel>`` (export reads them too)."""
    stream_of = {car.sensor(stream): stream for stream in wire.SENSOR_STREAM_KINDS}
    return car.frame, wire.CAR_FRAME, {f"{stream_of[key]}_{ch}": col
                                       for key, _, cols in _streams(car)
                                       for ch, col in cols.items()}


def _twin_streams(car: CarKeys) -> list[list[tuple[str, wire.Kind, dict[str, str]]]]:
    """The ways a recording holds the twin's outputs for the cabin IMU, the one of now
    first: each a list of (key, kind, {channel: column}). Now one batch a block
    (:data:`twin.bus.wire.TWIN_OUTPUT`, its channels named as the columns); recordings
    made before it hold the prediction and the residual on keys of their own."""
    out = wire.TWIN_OUTPUT
    return [[(car.output, out, {c: c for c in out.channels})],
            [(f"{car.twin_base}/predicted/imu/cabin", IMU,
              {c: f"predicted_{c}" for c in IMU.channels}),
             (f"{car.twin_base}/residual/imu/cabin", RESIDUAL,
              {c: f"residual_{c}" for c in RESIDUAL.channels})]]


@dataclass
class ImportSummary:
    source: str
    out: str
    samples: int
    rate_hz: float
    messages: dict[str, int]
    zero_filled: dict[str, list[str]]
    ignored_columns: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"source": self.source, "file": self.out, "samples": self.samples,
                "rate_hz": self.rate_hz, "messages": self.messages,
                "zero_filled": self.zero_filled, "ignored_columns": self.ignored_columns}


def import_csv(csv_path: str | Path, out: str | Path, car: CarKeys) -> ImportSummary:
    """Write an interchange CSV file as an MCAP recording of wire batches."""
    rec = interchange.read_csv(csv_path)
    rate = interchange.sampling_rate(rec.t, str(csv_path))
    t_ns = np.round(rec.t * 1e9).astype(np.int64)
    dt_ns = int(round(1e9 / rate))
    plan, zero = [], {}
    for key, kind, cols in _streams(car):
        present = {ch: col for ch, col in cols.items() if col in rec}
        if not present:
            continue
        data = np.zeros((len(rec), len(kind.channels)))
        for j, ch in enumerate(kind.channels):
            if ch in present:
                data[:, j] = rec[present[ch]]
        missing = [ch for ch in kind.channels if ch not in present]
        if missing:
            zero[key] = missing
        plan.append((key, kind, data))
    if not plan:
        raise InputError(f"{csv_path}: no stream columns besides 't' (need any of: "
                         f"{', '.join(c for c in interchange.KNOWN_COLUMNS if c != 't')})")
    writer = mcap_io.RecordingWriter(out, info={"recorder": "twin recording import",
                                                "source": str(csv_path)})
    counts: dict[str, int] = {}
    wall0_ns = time.time_ns() - int(t_ns[0])  # the file's first sample: now
    try:
        # Interleave the streams batch by batch, as they would arrive from the tower;
        # chunks close by size only (now_s fixed: an import has no bus to keep up with).
        for seq, k0 in enumerate(range(0, len(rec), BATCH_SAMPLES)):
            k1 = min(k0 + BATCH_SAMPLES, len(rec))
            for key, kind, data in plan:
                batch = wire.Batch(kind, seq, int(t_ns[k0]), dt_ns, data[k0:k1],
                                   int(t_ns[k1 - 1]))
                writer.add(key, batch, received_ns=wall0_ns + int(t_ns[k1 - 1]), now_s=0.0)
                counts[key] = counts.get(key, 0) + 1
    finally:
        writer.close()
    return ImportSummary(str(csv_path), str(out), len(rec), round(rate, 6), counts, zero,
                         interchange.unknown_columns(rec))


@dataclass
class _Stream:
    key: str
    t_ns: np.ndarray
    dt_ns: int
    data: np.ndarray


def _collect(rec: mcap_io.Recording, key: str) -> _Stream | None:
    batches = []
    for m in rec.messages:
        if m.key == key:
            try:
                batches.append(m.batch)
            except wire.WireError as exc:
                raise InputError(f"{rec.path}: {key}: {exc}") from None
    if not batches:
        return None
    t = np.concatenate([b.times_ns() for b in batches])
    data = np.concatenate([b.data for b in batches])
    order = np.argsort(t, kind="stable")
    t, data = t[order], data[order]
    keep = np.concatenate([[True], np.diff(t) > 0])  # duplicates: keep the first
    return _Stream(key, t[keep], int(np.median([b.dt_ns for b in batches])), data[keep])


@dataclass
class ExportSummary:
    source: str
    out: str
    car: str
    rows: int
    columns: list[str]
    skipped_keys: list[str]
    recovered: bool

    def as_dict(self) -> dict:
        return {"source": self.source, "file": self.out, "car": self.car, "rows": self.rows,
                "columns": self.columns, "skipped_keys": self.skipped_keys,
                "recovered": self.recovered}


@dataclass
class AlignedColumns:
    """One car's tower streams of a recording as interchange columns on common times."""

    car: str
    columns: dict[str, np.ndarray]
    skipped_keys: list[str]
    recovered: bool


def _car_of(rec: mcap_io.Recording, mcap_path, car: str | None) -> CarKeys:
    cars = sorted({(p[0].tower, p[0].car) for c in rec.channels.values()
                   if (p := parse_sensor_key(c.key))})
    if car is None:
        if len(cars) != 1:
            names = ", ".join("/".join(c) for c in cars) or "none"
            raise InputError(f"{mcap_path}: {len(cars)} cars ({names}); "
                             "choose one with --car TOWER/CAR")
        return CarKeys(*cars[0])
    tower, _, name = car.partition("/")
    ck = CarKeys(tower, name)
    if (ck.tower, ck.car) not in cars:
        raise InputError(f"{mcap_path}: no streams of car {car!r}")
    return ck


def aligned_columns(mcap_path: str | Path, car: str | None = None,
                    twin: bool = False) -> AlignedColumns:
    """The tower streams of one car of a recording as interchange columns, with the
    twin's outputs if ``twin`` (see the module docstring for the alignment)."""
    rec = mcap_io.read_recording(mcap_path)
    ck = _car_of(rec, mcap_path, car)
    streams, columns = [], {}
    for key, kind, cols in [*_streams(ck), _frame_stream(ck)]:
        s = _collect(rec, key)
        if s is not None:
            streams.append((s, kind, cols))
    if not streams:
        raise InputError(f"{mcap_path}: car {ck.tower}/{ck.car} has no exportable stream")
    if twin:
        outputs = []
        for way in _twin_streams(ck):
            outputs = [(s, kind, cols) for key, kind, cols in way
                       if (s := _collect(rec, key)) is not None]
            if outputs:
                break
        if not outputs:
            raise InputError(f"{mcap_path}: no twin output of {ck.tower}/{ck.car} "
                             f"({ck.output}) in the recording")
        streams += outputs
    ref = streams[0][0]
    rows = np.ones(len(ref.t_ns), dtype=bool)
    picks = []
    for s, kind, cols in streams:
        if abs(s.dt_ns - ref.dt_ns) > 1e-3 * ref.dt_ns:
            raise InputError(f"{mcap_path}: {s.key} runs at {1e9 / s.dt_ns:.6g} Hz, "
                             f"{ref.key} at {1e9 / ref.dt_ns:.6g} Hz; resample first")
        j = np.clip(np.searchsorted(s.t_ns, ref.t_ns), 1, len(s.t_ns) - 1) \
            if len(s.t_ns) > 1 else np.zeros(len(ref.t_ns), dtype=int)
        if len(s.t_ns) > 1:
            j = np.where(np.abs(s.t_ns[j - 1] - ref.t_ns) <= np.abs(s.t_ns[j] - ref.t_ns),
                         j - 1, j)
        rows &= np.abs(s.t_ns[j] - ref.t_ns) <= ref.dt_ns // 2
        picks.append((s, kind, cols, j))
    if not rows.any():
        raise InputError(f"{mcap_path}: the streams of {ck.tower}/{ck.car} share no "
                         "sample times")
    columns["t"] = ref.t_ns[rows] * 1e-9
    for s, kind, cols, j in picks:
        for ch, col in cols.items():
            columns[col] = s.data[j[rows], kind.channels.index(ch)]
    used = {s.key for s, *_ in streams}
    skipped = sorted(c.key for c in rec.channels.values() if c.key not in used)
    return AlignedColumns(f"{ck.tower}/{ck.car}", columns, skipped, rec.recovered)


def export_csv(mcap_path: str | Path, out: str | Path, car: str | None = None,
               twin: bool = False) -> ExportSummary:
    """Write the tower streams of one car of a recording (and the twin's outputs if
    ``twin``) as an interchange CSV."""
    aligned = aligned_columns(mcap_path, car, twin)
    interchange.write_csv(out, aligned.columns, precision=17)
    return ExportSummary(str(mcap_path), str(out), aligned.car,
                         len(aligned.columns["t"]), list(aligned.columns),
                         aligned.skipped_keys, aligned.recovered)


HEALTH_NUMBERS = tuple(k for k, v in health.SCHEMA["properties"].items()
                       if v.get("type") in ("integer", "number"))


def export_health(mcap_path: str | Path, out: str | Path, car: str | None = None) \
        -> ExportSummary:
    """Write one car's health messages as a CSV: ``t`` (receipt, Unix s), ``running``
    (1 or 0) and the numbers of :data:`twin.record.health.SCHEMA`, one row each."""
    rec = mcap_io.read_recording(mcap_path)
    keys = sorted(c.key for c in rec.channels.values() if health.is_health_key(c.key))
    if car is not None:
        tower, _, name = car.partition("/")
        keys = [k for k in keys if k == CarKeys(tower, name).health]
    if len(keys) != 1:
        raise InputError(f"{mcap_path}: {len(keys)} health channels "
                         f"({', '.join(keys) or 'none'})"
                         + ("; choose one with --car TOWER/CAR" if len(keys) > 1 else ""))
    docs = [(m.log_time_ns, m.doc) for m in rec.messages if m.key == keys[0]]
    if not docs:
        raise InputError(f"{mcap_path}: {keys[0]} has no messages")
    columns = {"t": np.array([t for t, _ in docs], dtype=np.int64) * 1e-9,
               "running": np.array([d.get("status") == "running" for _, d in docs], float)}
    for name in HEALTH_NUMBERS:
        columns[name] = np.array([float(d.get(name) or 0.0) for _, d in docs])
    interchange.write_csv(out, columns, precision=17)
    used = {keys[0]}
    return ExportSummary(str(mcap_path), str(out), keys[0].split("/", 1)[1].rsplit("/", 1)[0],
                         len(docs), list(columns),
                         sorted(c.key for c in rec.channels.values() if c.key not in used),
                         rec.recovered)
