"""A stored MCAP recording is read in memory by the comfort report and the
identification run: the same figures as through the CSV export a user can make."""

import json

import numpy as np
import pytest

from twin.bus.keys import CarKeys
from twin.interchange import read_csv, write_csv
from twin.record.csv_io import aligned_columns, export_csv, import_csv
from twin.server.recordings import default_limits
from twin.server.routes.comfort import file_report, recording_report
from twin.tower.offline import scenario_columns
from twin.tower.scenario import load_scenario


@pytest.fixture(scope="module")
def mcap(tmp_path_factory):
    """Four seconds of the demo scenario's streams as an MCAP recording of the bus."""
    tmp = tmp_path_factory.mktemp("in-memory")
    write_csv(tmp / "demo.csv", scenario_columns(load_scenario("demo"), 4.0))
    import_csv(tmp / "demo.csv", tmp / "demo.mcap", CarKeys("rottweil", "car1"))
    return tmp / "demo.mcap"


def test_the_comfort_report_of_an_mcap_equals_that_of_its_csv_export(mcap, tmp_path):
    limits = default_limits()
    csv = tmp_path / "export.csv"
    export_csv(mcap, csv)
    from_memory = recording_report(mcap, "demo.mcap", limits)
    from_file = file_report(csv, "demo.mcap", limits)
    assert from_memory["source"] == "demo.mcap"
    assert json.dumps(from_memory, sort_keys=True) == json.dumps(from_file, sort_keys=True)


def test_the_aligned_columns_are_what_the_csv_export_holds(mcap, tmp_path):
    csv = tmp_path / "export.csv"
    export_csv(mcap, csv)
    in_memory = aligned_columns(mcap).columns
    from_file = read_csv(csv).columns
    assert list(in_memory) == list(from_file)
    for name, column in from_file.items():
        np.testing.assert_array_equal(np.asarray(in_memory[name], float), column,
                                      err_msg=name)
