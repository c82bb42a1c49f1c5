"""``twin record`` and ``twin live`` with nobody on the hub: a warning on stderr after
``[bus] no_data_warning_s`` and exit status 1 at the end; with data, exit 0. Real
processes on loopback, multicast scouting off (config/bus.toml)."""

import pytest
from path_helpers import cleanup, hub_endpoint, live_run, twin

from twin.progress import no_data_after_s

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("command, what", [("record", "multi/** twin/**"),
                                           ("live", "multi/*/*")])
def test_nothing_on_the_hub_is_said_and_exits_1(tmp_path, command, what):
    hub = hub_endpoint()  # a free port: nothing listens there
    args = [tmp_path / "x.mcap"] if command == "record" else []
    p = twin(command, *args, "--hub", hub, "--json")
    try:
        p.wait_line(f"twin {command}: no data on {what} after {no_data_after_s():g} s: "
                    f"is the hub (tower side at {hub}) reachable?", timeout_s=60)
        p.interrupt()
        p.p.wait(timeout=60)
    finally:
        cleanup(p)
    p._t.join(timeout=5)
    assert p.p.returncode == 1, p.stderr
    assert f"twin {command}: received nothing on {what} (tower side at {hub}): exit " \
           "status 1" in p.stderr
    assert p.stderr.count("no data on") == 1, p.stderr


def test_with_data_record_and_live_exit_0(tmp_path):
    # live_run checks that the emulator, twin live and twin record all exit 0
    out, summary = live_run(tmp_path, 2, 1.0, tag="silence")
    assert summary["cars"], summary
    assert out.stat().st_size > 0
