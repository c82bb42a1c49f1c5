"""Sharded twin workers behind a router: every car has one worker, a killed worker's cars
move within 2 s, a late worker takes its share.

All separate processes on loopback: a ``twin router``, three ``twin live --worker``
clients, a ``twin emulate --cars 12`` client (slower than real time, so that two cores
carry the emulator's twelve plants and the workers). This test's own zenoh session, a
client of the router too, watches with :class:`twin.live.fleet.FleetWatch`.
"""

import json
import time

import pytest
from path_helpers import ROOT, cleanup, free_port, free_udp_port, hub_endpoint, twin

from twin.bus.keys import worker_health
from twin.bus.session import load_bus_config, open_session
from twin.live.fleet import FleetWatch
from twin.live.sharding import owner_of
from twin.procs import wait_for

pytestmark = pytest.mark.integration

CARS = 12
SPEED = 0.5  # of real time: the emulator's 12 plants and 3 workers on 2 cores
HANDOVER_LIMIT_S = 2.0


def car_names():
    return {f"twin/rottweil/car{i}" for i in range(1, CARS + 1)}


def followed_by_one(watch, workers):
    """Every car's outputs come from one publisher now, and its health names the worker
    the rule gives it over ``workers``."""
    snap = watch.snapshot()
    cars = snap["cars"]
    if set(cars) != car_names():
        return None
    for car, view in cars.items():
        expected = owner_of(car.replace("twin/", "multi/", 1), workers)
        if view["followers_now"] != 1 or view["worker"] != expected:
            return None
    return snap


@pytest.fixture
def fleet(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = tmp_path / "bus.toml"
    bus.write_text('schema = "multi-twin.bus.v1"\n[session]\nmode = "client"\n'
                   f'hub = "{endpoint}"\nmulticast_scouting = false\n')
    procs = {}
    session = watch = None
    try:
        procs["router"] = twin("router", "--listen", endpoint)
        procs["router"].wait_line("twin router:")
        session = open_session(load_bus_config(bus))
        watch = FleetWatch(session)

        def start_worker(name):
            procs[name] = twin("live", "--worker", "--worker-id", name, "--bus", bus,
                               "--json", name=name)
            procs[name].wait_line(f"worker {name} following", timeout_s=60)

        for name in ("w1", "w2", "w3"):
            start_worker(name)
        procs["emulator"] = twin("emulate", "--cars", CARS, "--bus", bus, "--join",
                                 "--speed", SPEED, "--step-batches", 2, "--duration", 60,
                                 "--json")
        yield watch, procs, start_worker
    finally:
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
        cleanup(*procs.values())


def test_workers_share_the_cars_take_over_a_killed_ones_and_give_a_new_one_its_share(fleet):
    watch, procs, start_worker = fleet
    workers = ["w1", "w2", "w3"]
    before = wait_for(lambda: followed_by_one(watch, workers), 90,
                      "12 cars, each followed by the worker the rule names")
    shares = {w: sorted(c for c, v in before["cars"].items() if v["worker"] == w)
              for w in workers}
    victim = max(workers, key=lambda w: len(shares[w]))
    assert shares[victim], shares

    procs[victim].p.kill()  # kill -9: no goodbye, the router sees the link close
    t_kill = time.time()
    workers.remove(victim)
    after = wait_for(lambda: followed_by_one(watch, workers), 10,
                     f"{victim}'s cars followed by the others")
    for car in shares[victim]:
        moves = [h for h in after["cars"][car]["handovers"] if h["t_s"] > t_kill]
        assert len(moves) == 1, (car, after["cars"][car])
        move = moves[0]
        print(f"{car}: {move['from_worker']} -> {move['to_worker']} "
              f"{move['t_s'] - t_kill:.3f} s after the kill, outputs missing "
              f"{move['gap_s']:.3f} s of sensor time ({move['wall_gap_s']:.3f} s wall)")
        assert move["t_s"] - t_kill < HANDOVER_LIMIT_S, (car, move)
        assert move["from_worker"] == victim and move["to_worker"] in workers, move
        # the gap is counted: sensor time no twin covered (negative: the two overlap)
        assert abs(move["gap_s"]) < HANDOVER_LIMIT_S * SPEED + 0.5, move
    untouched = [c for w in workers for c in shares[w]]
    assert all(not [h for h in after["cars"][c]["handovers"] if h["t_s"] > t_kill]
               for c in untouched), "a car of a live worker moved"

    start_worker("w4")
    workers.append("w4")
    joined = wait_for(lambda: followed_by_one(watch, workers), 15, "w4 takes its share")
    w4_cars = [c for c, v in joined["cars"].items() if v["worker"] == "w4"]
    assert w4_cars, "the rule gives w4 no car of 12: the test's names need changing"

    # the workers' own account agrees: stop one politely and read its summary
    procs["w4"].interrupt()
    summary = procs["w4"].json()
    assert sorted(summary["worker"]["cars"]) == sorted(
        c.replace("twin/", "multi/", 1) for c in w4_cars)
    assert {e["car"] for e in summary["worker"]["events"] if e["change"] == "taken"} >= \
        {c.replace("twin/", "multi/", 1) for c in w4_cars}


D_KEY = "bearing.d_Nms_per_rad"


def test_a_server_that_is_a_worker_shows_its_share_and_a_joining_worker_takes_the_rest(
        tmp_path):
    """``twin serve --worker`` alone follows every car of its embedded emulator; once a
    ``twin live --worker`` joins, each follows the cars the rule gives it, none twice,
    and the server's /api/cars shows the other's cars too, from their health, with their
    outputs from the bus in its buffers (comfort works on them; a live gap diagnosis, which
    needs the twin's inputs, is refused with the reason).

    Parameters over the bus: a version put in force before the other worker starts is
    the one it runs (it asks the server on ``twin/@params``, again if a query finds no
    one); one put in force later reaches every car's twin on both workers, with the same
    digest; a malformed set on the bus is refused and counted, and the set in force
    stays."""
    from server_helpers import ServedTwin
    cars = {f"multi/rottweil/car{i}" for i in range(1, 7)}

    def followed(served):
        return {f"multi/{e['car']}": e["worker"]
                for e in served.client.get("/api/cars").json()}

    def new_version(served, factor):
        d = served.client.get("/api/params").json()["values"]
        damping = next(v["value"] for v in d if v["key"] == D_KEY)
        r = served.client.put("/api/params", json={
            "values": {D_KEY: [x * factor for x in damping]}, "note": "bus test"})
        assert r.status_code == 201, r.text
        return r.json()["version"]

    def every_car_runs(served, version):
        entries = served.client.get("/api/cars").json()
        runs = {f"multi/{e['car']}": e["params_version"] for e in entries}
        digests = {e["health"].get("params", {}).get("digest") for e in entries}
        return digests if set(runs) == cars and set(runs.values()) == {version} else None

    with ServedTwin(tmp_path, speed=0.5, viser=False,
                    extra=("--worker", "--emulator-cars", 6)) as served:
        def all_cars():
            entries = served.client.get("/api/cars").json()
            now = {f"multi/{e['car']}": e["worker"] for e in entries if e["followed_here"]}
            return now if set(now) == cars else None

        alone = wait_for(all_cars, 90, "the server's twin on all 6 cars")
        server_id = set(alone.values())
        assert len(server_id) == 1, alone
        (server_id,) = server_id
        v1 = new_version(served, 1.01)
        wait_for(lambda: every_car_runs(served, v1), 30, f"the server's twins on version {v1}")
        other = twin("live", "--worker", "--worker-id", "other", "--hub", served.hub,
                     "--json", name="other")
        session = None
        try:
            other.wait_line("worker other following", timeout_s=60)
            mine = {c for c in cars if owner_of(c, [server_id, "other"]) == server_id}
            def split():
                entries = served.client.get("/api/cars").json()
                here = {f"multi/{e['car']}" for e in entries if e["followed_here"]}
                there = {f"multi/{e['car']}": (e["worker"], e["params_version"])
                         for e in entries if not e["followed_here"]}
                return (here, there) if here == mine and set(there) == cars - mine \
                    else None

            # the server follows its share and shows the other's cars from their health
            here, there = wait_for(split, 30, "the server keeps its share, shows the rest")
            # the joiner runs the version in force, put before it started (so never
            # announced to it: it has it by asking)
            wait_for(lambda: every_car_runs(served, v1), 30,
                     f"the joiner's twins on version {v1}")
            assert set(followed(served)) == cars
            # the other's outputs reach the server's buffers: plots and comfort for them
            remote = sorted(there)[0].removeprefix("multi/")

            def buffered():
                entry = next(e for e in served.client.get("/api/cars").json()
                             if e["car"] == remote)
                return entry["samples_buffered"] > 1500
            wait_for(buffered, 30, f"{remote}'s outputs buffered from the bus")
            r = served.client.get("/api/comfort", params={"car": remote, "window_s": 1.0})
            assert r.status_code == 200, r.text
            r = served.client.post("/api/gap", json={"live": {"car": remote, "window_s": 1.0}})
            assert r.status_code == 422 and "another twin worker" in r.text, r.text
            v2 = new_version(served, 1.02)
            digests = wait_for(lambda: every_car_runs(served, v2), 30, f"every car on version {v2}")
            assert len(digests) == 1 and None not in digests, digests
            # a malformed set from anyone on the bus: refused, counted, v2 stays
            session = open_session(load_bus_config().with_hub(served.hub))
            refused = {}
            health_sub = session.declare_subscriber(  # noqa: F841 (held while it listens)
                worker_health("other"),
                lambda s: refused.update(n=json.loads(s.payload.to_bytes())["params_refused"]))
            wait_for(lambda: "n" in refused, 30, "the other worker's health")
            assert refused["n"] == 0, refused
            # a put before the session's routes exist is dropped: wait for them
            pub = session.declare_publisher("twin/@params")
            wait_for(lambda: pub.matching_status.matching, 30,
                     "a route to the workers' parameter subscribers")
            pub.put(b'{"schema": "multi-twin.params.v1", "version": 99}')
            wait_for(lambda: refused["n"] >= 1, 30,
                     "the refusal counted in the other worker's health")
            assert every_car_runs(served, v2) == digests
            other.interrupt()
            summary = other.json()
        finally:
            if session is not None:
                session.close()
            cleanup(other)
    assert set(summary["cars"]) == cars - mine
    assert all(h["worker"] == "other" and h["outputs"] > 0 and h["params"]["version"] == v2
               for h in summary["cars"].values()), summary["cars"]
    assert summary["worker"]["params"]["version"] == v2
    assert summary["worker"]["params_refused"] == 1, summary["worker"]


@pytest.mark.parametrize("source", ["bridge", "replay"])
def test_the_bridge_and_the_replayer_announce_their_cars_for_the_workers(source):
    """Workers learn of cars from liveliness tokens on the car's key base: a tower's
    bridge and a replayed recording hold one while they publish."""
    hub = hub_endpoint()
    if source == "bridge":
        proc = twin("bridge", "--bind", f"127.0.0.1:{free_udp_port()}", "--hub", hub)
        proc.wait_line("twin bridge: udp")
        expected = "multi/rottweil/car1"
    else:
        proc = twin("replay", ROOT / "tests" / "data" / "recording_v1.mcap", "--hub", hub,
                    "--loop", "--wait", "0")
        expected = None  # the recording's car, whatever it is
    session = None
    try:
        session = open_session(load_bus_config().with_hub(hub))

        def cars():
            replies = session.liveliness().get("multi/*/*", timeout=2.0)
            return {str(r.ok.key_expr) for r in replies if r.ok is not None}

        found = wait_for(cars, 30, f"a car token from {source}")
    finally:
        if session is not None:
            session.close()
        cleanup(proc)
    assert len(found) == 1, found
    if expected is not None:
        assert found == {expected}
