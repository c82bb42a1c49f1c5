"""The batch schema (twin/schemas/multi_twin/v2/batch.proto): the committed generated
code is protoc's output for it; a decoder protoc builds from the schema alone reads the
test vectors, whose bytes our encoder writes exactly; a "v2.1" schema with one more
field reads our batches and ours read its."""

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.bus import wire

ROOT = Path(__file__).resolve().parents[1]
SCHEMAS = ROOT / "twin" / "schemas"
PROTO = Path("multi_twin/v2/batch.proto")  # relative to SCHEMAS: its package's path
VECTORS = SCHEMAS / "test_vectors"


def protoc(include: Path, out: Path, proto: Path = PROTO) -> Path:
    """Run the standard generator (grpcio-tools' protoc); the generated module's path."""
    out.mkdir(parents=True, exist_ok=True)
    p = subprocess.run([sys.executable, "-m", "grpc_tools.protoc", f"-I{include}",
                        f"--python_out={out}", str(proto)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return out / proto.with_name(proto.stem + "_pb2.py")


def run_standalone(code: str, path: Path, *args) -> str:
    """Python on ``path`` only (plus the installed protobuf): no project code."""
    for pkg in (path / "multi_twin", path / "multi_twin" / "v2"):
        (pkg / "__init__.py").touch()
    p = subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=path,
                       env={"PYTHONPATH": str(path), "PATH": "/usr/bin:/bin"},
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return p.stdout


@pytest.mark.integration
def test_committed_code_is_what_protoc_generates(tmp_path):
    """Regenerated from the schema, byte for byte: the .proto and the _pb2.py cannot
    drift apart."""
    fresh = protoc(SCHEMAS, tmp_path)
    committed = SCHEMAS / PROTO.with_name("batch_pb2.py")
    assert fresh.read_bytes() == committed.read_bytes(), (
        f"{committed} is stale: python -m grpc_tools.protoc -I twin/schemas "
        f"--python_out=twin/schemas twin/schemas/{PROTO}")


# The reading side of a third party: protoc's decoder, the CRC computed as batch.proto
# says, the samples unpacked with struct. Prints what it read as JSON.
READ_VECTORS = r"""
import json, struct, sys, zlib
from pathlib import Path
from multi_twin.v2 import batch_pb2
out = {}
for path in sys.argv[1:]:
    raw = bytes.fromhex(Path(path).read_text())
    m = batch_pb2.SampleBatch.FromString(raw)
    crc = zlib.crc32(raw[:-5]) if raw[-5] == (11 << 3) | 5 else None
    vals = struct.unpack(f"<{m.sample_count * m.channel_count}d", m.samples_f64le)
    c = m.channel_count
    out[Path(path).stem] = {
        "fields": {"kind": batch_pb2.StreamKind.Name(m.kind),
                   "channel_count": c, "sample_count": m.sample_count,
                   "sequence_number": m.sequence_number,
                   "first_sample_time_ns": m.first_sample_time_ns,
                   "sample_interval_ns": m.sample_interval_ns,
                   "publish_time_ns": m.publish_time_ns, "stream": m.stream,
                   "crc32": m.crc32},
        "crc_ok": m.HasField("crc32") and crc == m.crc32,
        "samples": [list(vals[i:i + c]) for i in range(0, len(vals), c)]}
assert "twin" not in sys.modules
print(json.dumps(out))
"""


def v2_vectors() -> list[Path]:
    found = sorted(p for p in VECTORS.glob("*.hex") if not p.name.startswith("v1_"))
    assert len(found) >= 3
    return found


def expected(hex_path: Path) -> dict:
    return json.loads(hex_path.with_suffix(".json").read_text())


@pytest.mark.integration
def test_vectors_read_by_a_decoder_protoc_builds_from_the_schema(tmp_path):
    gen = tmp_path / "gen"
    shutil.copytree(SCHEMAS / "multi_twin", tmp_path / "src" / "multi_twin",
                    ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    protoc(tmp_path / "src", gen)
    got = json.loads(run_standalone(READ_VECTORS, gen, *v2_vectors()))
    for path in v2_vectors():
        want = expected(path)
        assert got[path.stem]["fields"] == want["fields"], path.name
        assert got[path.stem]["crc_ok"], path.name
        assert got[path.stem]["samples"] == want["samples"], path.name


@pytest.mark.parametrize("path", v2_vectors(), ids=lambda p: p.stem)
def test_our_encoder_writes_the_vectors_exactly(path):
    want = expected(path)
    f = want["fields"]
    kind = wire.KIND_BY_NAME[f["kind"].removeprefix("STREAM_KIND_").lower()]
    batch = wire.Batch(kind, f["sequence_number"], f["first_sample_time_ns"],
                       f["sample_interval_ns"], np.array(want["samples"]),
                       f["publish_time_ns"], f["stream"])
    assert wire.encode(batch) == bytes.fromhex(path.read_text())
    back = wire.decode(bytes.fromhex(path.read_text()), kind)
    assert (back.seq, back.t0_ns, back.dt_ns, back.publish_ns, back.stream) == \
        (batch.seq, batch.t0_ns, batch.dt_ns, batch.publish_ns, batch.stream)
    assert np.array_equal(back.data, batch.data)


def test_version_1_vector_still_decodes():
    path = VECTORS / "v1_imu.hex"
    want = expected(path)
    b = wire.decode(bytes.fromhex(path.read_text()))
    f = want["fields"]
    assert (b.kind.name, b.seq, b.t0_ns, b.dt_ns, b.publish_ns) == \
        ("imu", f["sequence_number"], f["first_sample_time_ns"], f["sample_interval_ns"],
         f["publish_time_ns"])
    assert b.data.tolist() == want["samples"]


# a later minor version: one more field, with a number of its own
NEW_FIELD = "  double cabin_temperature_K = 12;  // v2.1: the IMU's temperature\n"

# The v2.1 side: reads our batch (argv[1], hex), writes one with the new field set
# (argv[2]), the CRC as batch.proto defines it; prints what it read.
V21_SIDE = r"""
import json, struct, sys, zlib
from pathlib import Path
from multi_twin.v2 import batch_pb2
ours = batch_pb2.SampleBatch.FromString(bytes.fromhex(Path(sys.argv[1]).read_text()))
read = {"seq": ours.sequence_number, "t0": ours.first_sample_time_ns,
        "n": ours.sample_count, "temperature": ours.cabin_temperature_K,
        "samples": list(struct.unpack(f"<{ours.sample_count * ours.channel_count}d",
                                      ours.samples_f64le))}
samples = struct.pack("<6d", 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
body = batch_pb2.SampleBatch(
    kind=batch_pb2.STREAM_KIND_IMU, channel_count=6, sample_count=1, sequence_number=99,
    first_sample_time_ns=5_000, sample_interval_ns=1_000_000, publish_time_ns=7,
    samples_f64le=samples, cabin_temperature_K=296.15).SerializeToString()
trailer = batch_pb2.SampleBatch(crc32=zlib.crc32(body)).SerializeToString()
Path(sys.argv[2]).write_text((body + trailer).hex())
print(json.dumps(read))
"""


@pytest.mark.integration
def test_a_reader_of_v2_reads_v2_1_and_the_other_way_round(tmp_path):
    """protoc compiles a copy of batch.proto with one added field; that decoder reads
    our batch (the new field at its default), and wire.decode reads its batch (the new
    field skipped)."""
    src = tmp_path / "src" / PROTO
    src.parent.mkdir(parents=True)
    text = (SCHEMAS / PROTO).read_text()
    end = text.index("  optional fixed32 crc32 = 11;")
    end = text.index("\n", end) + 1
    src.write_text(text[:end] + NEW_FIELD + text[end:])
    gen = tmp_path / "gen"
    protoc(tmp_path / "src", gen)
    data = np.arange(12.0).reshape(2, 6)
    ours = tmp_path / "ours.hex"
    ours.write_text(wire.encode(wire.Batch(wire.KIND_BY_NAME["imu"], 3, 10_000, 1_000_000,
                                           data, 1)).hex())
    theirs = tmp_path / "theirs.hex"
    read = json.loads(run_standalone(V21_SIDE, gen, ours, theirs))
    assert read == {"seq": 3, "t0": 10_000, "n": 2, "temperature": 0.0,
                    "samples": data.ravel().tolist()}
    payload = bytes.fromhex(theirs.read_text())
    assert struct.pack("<Bd", (12 << 3) | 1, 296.15) in payload  # field 12, a double
    b = wire.decode(payload, wire.KIND_BY_NAME["imu"])
    assert (b.seq, b.t0_ns, b.dt_ns, b.publish_ns) == (99, 5_000, 1_000_000, 7)
    assert b.data.tolist() == [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]]
