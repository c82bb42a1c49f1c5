"""The bus settings: every value in config/bus.toml, a deployment's file over it with
only what it changes, and bad keys or types named with the file."""

import pytest

from twin.bus.session import BusConfig, load_bus_config
from twin.errors import InputError

HEAD = 'schema = "multi-twin.bus.v1"\n'


def test_the_values_are_the_config_files_and_code_has_none():
    cfg = load_bus_config()
    assert (cfg.mode, cfg.hub, cfg.multicast_scouting) == ("peer", "tcp/127.0.0.1:7447",
                                                          False)
    with pytest.raises(TypeError):
        BusConfig()  # no value of its own


def test_a_deployments_file_changes_only_what_it_gives(tmp_path):
    path = tmp_path / "bus.toml"
    path.write_text(HEAD + '[session]\nmode = "client"\nhub = "tcp/router:7447"\n')
    cfg = load_bus_config(path)
    base = load_bus_config()
    assert (cfg.mode, cfg.hub) == ("client", "tcp/router:7447")
    assert (cfg.listen, cfg.gossip, cfg.tower, cfg.bridge_max_datagram_bytes) == \
        (base.listen, base.gossip, base.tower, base.bridge_max_datagram_bytes)


@pytest.mark.parametrize(("body", "message"), [
    ('[session]\nhub = 5\n', "key 'session.hub' = 5: expected a string"),
    ('[session]\nhubs = "x"\n', "unknown key 'session.hubs'"),
    ('[other]\nx = 1\n', "unknown key 'other'"),
    ('[session]\nconnect = [1]\n', "key 'session.connect[0]' = 1: expected a string"),
    ('[session]\nmode = "router"\n',
     "key 'session.mode' = 'router': expected one of 'peer', 'client'"),
    ('[bridge]\nmax_datagram_bytes = 0\n',
     "key 'bridge.max_datagram_bytes' = 0: expected an integer >= 1"),
])
def test_bad_keys_and_types_name_the_file_and_key(tmp_path, body, message):
    path = tmp_path / "deploy.toml"
    path.write_text(HEAD + body)
    with pytest.raises(InputError) as info:
        load_bus_config(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


def test_a_file_without_the_schema_line_is_refused(tmp_path):
    path = tmp_path / "bus.toml"
    path.write_text('[session]\nmode = "client"\n')
    with pytest.raises(InputError, match="key 'schema'"):
        load_bus_config(path)
