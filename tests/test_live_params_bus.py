"""The parameter set's payload on ``twin/@params`` (twin.live.params_bus): what a worker
takes and what it refuses, each refusal saying what is wrong."""

import json

import pytest

from twin import params as params_mod
from twin.errors import InputError
from twin.live import params_bus


@pytest.fixture(scope="module")
def params():
    return params_mod.load()


def test_a_set_comes_back_with_its_version_and_the_same_digest(params):
    changed = params.replace(**{"bodies.frame_cabin.mass_kg":
                                params["bodies.frame_cabin.mass_kg"] * 1.05})
    got, version, announced = params_bus.decode(params_bus.encode(changed, 7))
    assert version == 7 and announced > 0
    assert got.values == changed.values
    assert params_bus.digest(got) == params_bus.digest(changed) != params_bus.digest(params)
    assert params_bus.identity(got, 7) == {"version": 7, "digest": params_bus.digest(changed)}


def _doc(params, **change):
    doc = json.loads(params_bus.encode(params, 3))
    doc.update(change)
    return json.dumps(doc).encode()


@pytest.mark.parametrize("mutate, says", [
    (lambda p: b"\xff not json", "not JSON"),
    (lambda p: b"[1, 2]", "not a multi-twin.params.v1 object"),
    (lambda p: _doc(p, schema="multi-twin.params.v0"), "not a multi-twin.params.v1"),
    (lambda p: _doc(p, version="3"), "must be integers"),
    (lambda p: _doc(p, announced_ns=None), "must be integers"),
    (lambda p: _doc(p, version=True), "must be integers"),
    (lambda p: _doc(p, tree=[]), "'tree' must be"),
    (lambda p: _doc(p, digest="0" * 16), "digest does not match"),
    (lambda p: _doc(p, tree={**p.to_tree(), "extra": {"x": 1}}), "unknown key 'extra.x'"),
])
def test_a_bad_payload_is_refused_saying_what_is_wrong(params, mutate, says):
    with pytest.raises(InputError, match=says):
        params_bus.decode(mutate(params))


def test_a_follower_applies_newer_sets_once_and_counts_bad_ones(params, tmp_path):
    """A real zenoh session (loopback, no scouting): the follower takes a newer
    announcement, skips an older one and one that names the set it runs (a restarted
    server announcing again), and counts a malformed one."""
    import time

    from twin.bus.keys import PARAMS_KEY
    from twin.bus.session import load_bus_config, open_session
    from twin.bus.stream import DropLog
    from twin.procs import free_port
    session = open_session(load_bus_config().with_hub(f"tcp/127.0.0.1:{free_port()}"),
                           is_hub=True)
    applied = []
    drops = DropLog()
    try:
        follower = params_bus.ParamsFollower(session, lambda p, v: applied.append(v), drops)
        other = params.replace(**{"bodies.frame_cabin.mass_kg":
                                  params["bodies.frame_cabin.mass_kg"] * 1.02})
        older = params_bus.encode(params, 3)  # announced before the next, arrives after it
        time.sleep(0.001)
        first = params_bus.encode(other, 4)
        time.sleep(0.001)
        again = params_bus.encode(other, 4)  # the same set announced again
        for payload in (first, older, again, b"junk", params_bus.encode(params, 5)):
            session.put(PARAMS_KEY, payload)
        deadline = time.monotonic() + 5
        while (len(applied) < 2 or drops.total() < 1) and time.monotonic() < deadline:
            time.sleep(0.01)
        follower.close()
    finally:
        session.close()
    assert applied == [4, 5]
    assert drops.total("refused parameter set") == 1


def test_a_follower_asks_again_until_it_hears_the_set_in_force(params):
    """A query that finds no queryable comes back empty at once (as while a new session
    has not yet learnt of the server's): the follower asks again in the background, so a
    set that is only answered on queries, never announced, still reaches it."""
    import time

    from twin.bus.keys import PARAMS_KEY
    from twin.bus.session import load_bus_config, open_session
    from twin.bus.stream import DropLog
    from twin.procs import free_port
    cfg = load_bus_config().with_hub(f"tcp/127.0.0.1:{free_port()}")
    hub = open_session(cfg, is_hub=True)
    worker = open_session(cfg)
    applied = []
    try:
        started = time.monotonic()
        follower = params_bus.ParamsFollower(worker, lambda p, v: applied.append(v),
                                             DropLog())
        waited_s = time.monotonic() - started
        assert applied == [] and follower.asking
        payload = params_bus.encode(params, 9)
        queryable = hub.declare_queryable(  # noqa: F841 (held while it answers)
            PARAMS_KEY, lambda q: q.reply(PARAMS_KEY, payload))
        deadline = time.monotonic() + 3 * params_bus.RETRY_MAX_S
        while not applied and time.monotonic() < deadline:
            time.sleep(0.01)
        follower.close()
        assert not follower.asking
    finally:
        worker.close()
        hub.close()
    assert applied == [9]
    assert waited_s < params_bus.STARTUP_ASK_S + params_bus.QUERY_TIMEOUT_S
