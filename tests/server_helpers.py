"""A real ``twin serve`` for the API and browser tests: its own process, free loopback
ports, its own data directory and token, the embedded emulator on a private hub."""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

import httpx
from path_helpers import ROOT, cleanup, free_port, hub_endpoint, twin

from twin.procs import wait_for

TOKEN = "test-token-0123456789"


class ServedTwin:
    """``with ServedTwin(tmp_path) as s:`` then ``s.url``, ``s.client`` (token sent)."""

    def __init__(self, data_dir, scenario: str = "standstill", speed: float = 1.0,
                 extra: tuple = (), viser: bool = True, ready_timeout_s: float = 90.0):
        self.port, self.viser_port = free_port(), free_port()
        self.hub = hub_endpoint()
        args = ["serve", "--port", self.port, "--token", TOKEN, "--data-dir", data_dir,
                "--scenario", scenario, "--emulator-speed", speed, "--hub", self.hub,
                "--viser-port", self.viser_port, *extra]
        if not viser:
            args.append("--no-viser")
        self.proc = twin(*args, name="twin serve")
        try:
            line = self.proc.wait_line("dashboard:", ready_timeout_s)
        except BaseException:
            cleanup(self.proc)
            raise
        text = next(ln for t, ln in self.proc.lines if t == line and "dashboard:" in ln)
        self.dashboard_url = re.search(r"http://\S+", text).group(0)
        self.url = self.base = f"http://127.0.0.1:{self.port}"
        self.token = TOKEN
        self.client = httpx.Client(base_url=self.url, timeout=60.0,
                                   headers={"Authorization": f"Bearer {TOKEN}"})
        self.anonymous = httpx.Client(base_url=self.url, timeout=60.0)

    def __enter__(self) -> ServedTwin:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for c in (self.client, self.anonymous):
            with contextlib.suppress(Exception):
                c.close()
        cleanup(self.proc)

    def log_tail(self, n: int = 40) -> str:
        return "\n".join(self.proc.stderr.splitlines()[-n:])

    def wait_for_car(self, car: str = "rottweil/car1", samples: int = 1000,
                     timeout_s: float = 60.0) -> dict:
        """Until the twin has buffered ``samples`` of the car; its /api/cars entry."""
        def entry():
            return next((e for e in self.client.get("/api/cars").json()
                         if e["car"] == car and e["samples_buffered"] >= samples), None)
        try:
            return wait_for(entry, timeout_s, f"car {car} at {samples} samples", poll_s=0.2)
        except RuntimeError as exc:
            raise AssertionError(f"{exc}\n{self.proc.stderr}") from None


def scenario_recording(path, scenario: str = "fig6_cabin_mode", seconds: float = 40.0):
    """An interchange CSV of the tower emulator's plant playing ``scenario`` (no bus): the
    cabin and sledge IMUs, forces and travel a gap diagnosis reads."""

    from twin.tower.offline import write_scenario_csv
    from twin.tower.scenario import load_scenario
    return write_scenario_csv(load_scenario(scenario), seconds, path)


RUN_FINAL = {"done", "failed", "aborted"}


def wait_run(served: ServedTwin, run_id: str, timeout_s: float = 240.0,
             poll_s: float = 0.25) -> dict:
    """An identification run once it has ended (done, failed or aborted)."""
    def ended():
        run = served.anonymous.get(f"/api/ident/runs/{run_id}").json()
        return run if run["status"] in RUN_FINAL else None
    return wait_for(ended, timeout_s, f"run {run_id} to end", poll_s=poll_s)


def live_run_server_config(tmp_path) -> Path:
    """config/server.toml with 1 s of wall time ahead for live identification runs: at
    --emulator-speed 5 the default 0.5 s is 2.5 s of sensor time, and the shared test
    machine stalls a process for up to 0.8 s (tests/test_ident_runs.py)."""
    text = re.sub(r"^min_lead_wall_s = \S+", "min_lead_wall_s = 1.0",
                  (ROOT / "config" / "server.toml").read_text(), count=1, flags=re.M)
    path = Path(tmp_path) / "server.toml"
    path.write_text(text)
    return path
