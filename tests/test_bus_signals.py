"""A stop signal that lands while the main thread is inside ``Event.set`` must not
deadlock the process (a stopping parent's SIGTERM and its death signal arrive together:
an emulator hung that way for good, holding its port)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from path_helpers import ENV, ROOT

pytestmark = pytest.mark.integration

REENTRANT_SIGNAL = """
import os, signal, threading, time
from twin.bus.cli_common import set_on_signals
ev = threading.Event()
set_on_signals(ev)
with ev._cond:  # as inside ev.set() on the main thread, when the second signal lands
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.3)  # the handler runs here, between two bytecodes
print("set" if ev.wait(5) else "not set")
"""


def test_a_signal_inside_event_set_does_not_deadlock():
    run = subprocess.run([sys.executable, "-c", REENTRANT_SIGNAL], cwd=ROOT, env=ENV,
                         capture_output=True, text=True, timeout=30)
    assert run.stdout.strip() == "set", run.stderr
