"""Client mode through a router: the configuration for several machines works."""

import time

import pytest
from path_helpers import OUTPUT, batches, cleanup, free_port, twin

pytestmark = pytest.mark.integration


def test_emulator_twin_and_recorder_as_clients_of_a_router(tmp_path):
    """A `twin router`, and the emulator, the live twin and a recorder in client mode
    (a bus file with mode = "client"): the twin's residual reaches the recorder."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = tmp_path / "bus.toml"
    bus.write_text('schema = "multi-twin.bus.v1"\n[session]\nmode = "client"\n'
                   f'hub = "{endpoint}"\nmulticast_scouting = false\n')
    out = tmp_path / "client.mcap"
    router = em = live = rec = None
    try:
        router = twin("router", "--listen", endpoint)
        router.wait_line("twin router:")
        live = twin("live", "--bus", bus, "--json")
        live.wait_line("twin live:")
        rec = twin("record", out, "--bus", bus, "--keys", "twin/*/*/output/**", "--json")
        rec.wait_line("recording")
        # the emulator starts once the twin's subscriptions reach it through the router
        em = twin("emulate", "--bus", bus, "--join", "--duration", "3", "--speed", "2",
                  "--wait", "30", "--json")
        em.json(timeout_s=60)
        time.sleep(1.0)
        live.interrupt()
        live.json()
        rec.interrupt()
        rsum = rec.json()
    finally:
        cleanup(em, live, rec, router)
    assert rsum["messages"].get(OUTPUT, 0) >= 250
    assert len(batches(out)[OUTPUT]) >= 250
