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
