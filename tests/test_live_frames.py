"""Car frames: every sensor stream of a car in one batch a block (``[bridge] layout =
"frames"``), the same samples as the five streams in a fifth of the messages. The twin
steps them exactly as it steps the streams; the emulator, the bridge, the recorder, the
offline twin and the export carry them."""

import socket
import threading
import time

import numpy as np
import pytest
from path_helpers import CAR, DEMO, SENSOR_KEYS, batches, live_run, residual_series

from twin import params as params_mod
from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.session import load_bus_config, open_session
from twin.live.runner import LiveTwin
from twin.procs import free_port, wait_for
from twin.tower.emulator import Emulator, block_batches, block_frame, layout_keys
from twin.tower.scenario import load_scenario

KEYS = CarKeys("rottweil", "car1")


def _session():
    return open_session(load_bus_config().with_hub(f"tcp/127.0.0.1:{free_port()}"),
                        is_hub=True)


def _payloads(blocks, layout: str) -> list[tuple[str, bytes]]:
    """The blocks as a car's gateway sends them in ``layout``: (key, payload) in order."""
    keys = layout_keys(KEYS, layout)
    return [(keys[name], wire.encode(batch)) for seq, b in enumerate(blocks)
            for name, batch in block_batches(b, layout, seq).items()]


def test_a_car_frame_holds_the_five_streams_side_by_side():
    em = Emulator(load_scenario())
    block = em.step_block()
    frame = block_frame(block)
    kinds = [wire.STREAM_KIND[s] for s in wire.SENSOR_STREAM_KINDS]
    assert frame.shape == (10, sum(len(k.channels) for k in kinds)) == (10, 25)
    assert wire.CAR_FRAME.channels[:6] == tuple(f"cabin_{c}" for c in kinds[0].channels)
    assert wire.CAR_FRAME.channels[-3:] == ("travel_s", "travel_v", "travel_a")
    assert wire.CAR_FRAME.units[12:17] == ("N", "A", "A", "V", "V")  # actuator 1's state
    assert np.array_equal(frame[:, 12], block.actuator[:, 0, 0])  # actuator 1's force
    back = wire.decode(wire.encode(wire.Batch(wire.CAR_FRAME, 3, block.t0_ns, block.dt_ns,
                                              frame)), wire.CAR_FRAME)
    assert back.data.tobytes() == frame.tobytes() and back.seq == 3
    with pytest.raises(wire.WireError, match="3201 samples x 25 channels exceed"):
        wire.encode(wire.Batch(wire.CAR_FRAME, 0, 0, 1, np.zeros((3201, 25))))
    wire.encode(wire.Batch(wire.CAR_FRAME, 0, 0, 1, np.zeros((3200, 25))))


def test_the_twin_steps_car_frames_exactly_as_the_five_streams():
    """The same 300 emulated blocks, once as five batches a block and once as one car
    frame, into two live twins on a real zenoh session: the residuals are identical to
    the bit, and the frame twin took a fifth of the batches."""
    em = Emulator(load_scenario())
    blocks = [em.step_block() for _ in range(300)]
    session = _session()
    residuals = {}
    try:
        for layout in ("streams", "frames"):
            outs = []
            live = LiveTwin(session, "multi/rottweil/*", params_mod.load(),
                            on_output=lambda base, out, outs=outs: outs.append(out.residual))
            try:
                for key, payload in _payloads(blocks, layout):
                    live.take(key, payload, b"sourceid", time.perf_counter())
                rt = live.cars[KEYS.base]
                assert sum(g.accepted for g in rt.guards.values()) == \
                    300 * (5 if layout == "streams" else 1)
                assert live.drops.total() == 0
            finally:
                live.close(drain_s=1.0)
            residuals[layout] = np.vstack(outs)
    finally:
        session.close()
    assert residuals["frames"].shape == residuals["streams"].shape
    assert residuals["frames"].shape[0] >= 300 * 10 - 20  # all but the look-ahead
    assert residuals["frames"].tobytes() == residuals["streams"].tobytes()


def test_the_bridge_publishes_a_gateways_car_frames_on_the_frame_key():
    from twin.tower.bridge import Bridge
    session = _session()
    bridge = Bridge(session, KEYS, ("127.0.0.1", 0), 65000)
    got, arrived = [], threading.Event()
    sub = session.declare_subscriber(
        KEYS.frame, lambda s: (got.append(bytes(s.payload.to_bytes())), arrived.set()))
    stop = threading.Event()
    th = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    data = np.arange(250, dtype=float).reshape(10, 25)
    try:
        th.start()
        for seq, stream in enumerate(("frame", "cabin")):  # a frame named as a stream: bad
            sender.sendto(wire.encode(wire.Batch(wire.CAR_FRAME, seq, 5_000, 1_000_000,
                                                 data, stream=stream)), bridge.address)
        wait_for(lambda: arrived.is_set() and bridge.counts["malformed"] == 1, 10.0,
                 "the frame published and the misnamed one counted", poll_s=0.01)
    finally:
        stop.set()
        th.join(timeout=2)
        sender.close()
        sub.undeclare()
        bridge.close()
        session.close()
    b = wire.decode(got[0], wire.CAR_FRAME)
    assert np.array_equal(b.data, data) and b.t0_ns == 5_000 and b.stream == ""
    assert bridge.counts["published"] == 1


@pytest.mark.integration
def test_a_tower_of_car_frames_through_the_bus_the_recorder_and_back(tmp_path):
    """``[bridge] layout = "frames"``: the emulator (a process) publishes one frame a
    block and nothing on the five stream keys; ``twin live`` (a process) follows the car
    from them with nothing dropped; ``twin record`` keeps them; the offline twin over
    the file gives the live twin's residuals to the bit, and the export gives the
    interchange columns of every sample."""
    scenario = tmp_path / "frames.toml"
    scenario.write_text(f'base = "{DEMO}"\nname = "frames"\n\n[bridge]\nlayout = "frames"\n')
    path, summary = live_run(tmp_path, seconds=5, speed=4, scenario=scenario)
    recorded = batches(path)
    assert f"{CAR}/frame" in recorded and not set(SENSOR_KEYS) & set(recorded)
    assert sum(b.n for b in recorded[f"{CAR}/frame"]) == 5000
    health = summary["cars"][CAR]
    assert health["status"] == "running" and not health["drops"], health
    live_resid = residual_series(recorded)[1]
    assert len(live_resid) >= 5000 - 20

    from twin.live.offline import run_recording
    from twin.record.csv_io import aligned_columns
    offline = run_recording(path, params_mod.load())
    offline_resid = np.vstack([o.residual for o in offline.outputs])
    assert offline_resid.tobytes() == live_resid.tobytes()
    cols = aligned_columns(path).columns
    assert len(cols["t"]) == 5000
    frames = np.vstack([b.data for b in recorded[f"{CAR}/frame"]])
    assert np.array_equal(cols["f2"], frames[:, wire.CAR_FRAME.channels.index(
        "actuator2_force")])
    assert np.array_equal(cols["sledge_gz"], frames[:, 11])


def test_a_live_identification_run_takes_its_samples_from_car_frames():
    """The collector of a live identification run (on a real zenoh session) takes the
    forces, the cabin and sledge IMUs and the travel speed out of a car's frames."""
    from twin.bus.stream import BatchPublisher, DropLog
    from twin.server.ident_collector import SensorCollector
    session = _session()
    collector = SensorCollector(session, KEYS, DropLog())
    pub = BatchPublisher(session, KEYS.frame, wire.CAR_FRAME)
    rng = np.random.default_rng(3)
    frames = [rng.standard_normal((10, 25)) for _ in range(3)]
    try:
        wait_for(lambda: pub.matched, 10.0, "the collector's subscription")
        for k, data in enumerate(frames):
            pub.publish(1_000_000_000 + k * 10_000_000, 1_000_000, data)
        wait_for(lambda: collector.newest() == 30, 10.0, "three frames collected")
    finally:
        collector.close()
        pub.undeclare()
        session.close()
    sent = np.vstack(frames)
    col = wire.CAR_FRAME.channels.index
    store = collector.store
    assert np.array_equal(store.window("f1", 0, 30)[:, 0], sent[:, col("actuator1_force")])
    assert np.array_equal(store.window("f2", 0, 30)[:, 0], sent[:, col("actuator2_force")])
    assert np.array_equal(store.window("cabin", 0, 30), sent[:, 0:3])
    assert np.array_equal(store.window("sledge", 0, 30), sent[:, 6:12])
    speeds = frames[-1][:, col("travel_v")]
    assert store.speed_m_s == speeds[np.argmax(np.abs(speeds))]
    assert collector.missing() == []


def test_a_scenario_of_car_frames_reads_back_as_the_same_columns(tmp_path):
    """``write_scenario_mcap`` of the demo in both layouts: the gap diagnosis's reader
    (the CSV export's alignment) gives the same columns, to the bit, from either file."""
    from twin.gap.data import read_gap_data
    from twin.tower.offline import write_scenario_mcap
    columns = {}
    for layout in ("streams", "frames"):
        scenario = load_scenario()
        scenario.values["bridge"]["layout"] = layout
        path = write_scenario_mcap(scenario, 2.0, tmp_path / f"{layout}.mcap")
        keys = set(batches(path))
        assert (f"{CAR}/frame" in keys) == (layout == "frames")
        data = read_gap_data(path)
        columns[layout] = {name: getattr(data, name) for name in
                           ("t_s", "cabin", "sledge", "forces_N", "travel")}
    assert len(columns["frames"]["t_s"]) == 2000
    for name, values in columns["streams"].items():
        assert np.array_equal(columns["frames"][name], values), name
