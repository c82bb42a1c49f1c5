"""The progress helper: k of N, elapsed and what is left; a status line while a step
runs long; nothing from a command that ends within the interval."""

import io
import threading
import time

import pytest

from twin.cli_settings import load_cli_settings
from twin.errors import InputError
from twin.progress import Progress, duration_text


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_counted_log_lines_get_elapsed_and_left():
    clock, out = Clock(), io.StringIO()
    p = Progress("twin x", interval_s=5.0, stream=out, clock=clock)
    p.log("gap benchmark 'ci': 4 recordings")  # no count: passed on as it is
    assert p.status() == "twin x: 0 s elapsed"
    p.log("[     0 s] recording 0/4: 2 at a time")  # N known before the first is done
    clock.t += 20
    assert p.status() == "twin x: recording 0 of 4, 20 s elapsed"
    clock.t += 10
    p.log("[    30 s] recording 1/4 written: a (30 s)")
    clock.t += 30
    p.log("[    60 s] recording 2/4 written: b (30 s)")
    clock.t += 60
    p.log("recording 4/4 written: d")
    clock.t += 10
    p.log("diagnosis 1 of 4: a: none (10.0 s)")  # a new stage starts at the last step
    lines = out.getvalue().splitlines()
    assert lines[0] == "gap benchmark 'ci': 4 recordings"
    assert lines[1].endswith("[0 s elapsed]"), lines[1]
    lines.pop(1)
    assert lines[1].endswith("[30 s elapsed, about 1 min 30 s left]"), lines[1]
    assert lines[2].endswith("[1 min 00 s elapsed, about 1 min 00 s left]"), lines[2]
    assert lines[3].endswith("[2 min 00 s elapsed, recording done]"), lines[3]
    assert lines[4].endswith("[2 min 10 s elapsed, about 30 s left]"), lines[4]
    assert p.status() == "twin x: diagnosis 1 of 4, 2 min 10 s elapsed, about 30 s left"


def test_status_line_while_a_step_runs_long_and_none_for_a_short_command():
    out = io.StringIO()
    with Progress("twin y", interval_s=0.2, stream=out):
        pass  # ends at once: says nothing
    assert out.getvalue() == ""
    said = threading.Event()

    class Stream(io.StringIO):
        def write(self, s):
            if "twin y:" in s:
                said.set()
            return super().write(s)

    out = Stream()
    t0 = time.monotonic()
    with Progress("twin y", interval_s=0.2, stream=out) as p:
        p.step("case", 1, 3)
        assert said.wait(10), "no status line while the second case ran"
    assert time.monotonic() - t0 >= 0.2
    status = [line for line in out.getvalue().splitlines() if line.startswith("twin y:")]
    assert status and status[0].startswith("twin y: case 1 of 3, 0 s elapsed"), status


def test_duration_text():
    assert [duration_text(s) for s in (4.4, 65, 3725)] == ["4 s", "1 min 05 s", "1 h 02 min"]


def test_settings_are_checked(tmp_path):
    assert load_cli_settings()["progress"]["interval_s"] > 0
    bad = tmp_path / "cli.toml"
    bad.write_text('schema = "multi-twin.cli.v1"\n[progress]\ninterval_s = 5.0\nevery = 1\n'
                   '[bus]\nno_data_warning_s = 5.0\n')
    with pytest.raises(InputError, match="unknown key 'progress.every'"):
        load_cli_settings(bad)
