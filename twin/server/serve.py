"""``twin serve``: the twin server in one process.

It starts (unless ``--no-emulator``) the tower emulator as its own process, joins the
bus, runs the live twin of every car it sees, the identification runs, the 3D view
(viser, its own port) and the FastAPI app (uvicorn) with the REST API and the dashboard.
The line ``dashboard: http://HOST:PORT/?token=TOKEN`` on stderr says it is ready.

Supervision: the embedded emulator is restarted when it dies, after a wait that doubles
with every death in a row (``[supervision]`` of config/server.toml); a car whose twin
fails is marked failed (:mod:`twin.live.runner`); ``/api/health`` says ``degraded``
with the reasons while any part is down. What must survive a restart is kept under the
data directory: the parameter version in force (``params/active.json``), the last gap
result and the finished identification runs (``state/``).

Stop: SIGTERM or SIGINT ends every part within ``[shutdown] deadline_s``, a second
signal at once (:mod:`twin.server.shutdown`, :func:`stop_parts`).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from twin.bus.session import load_bus_config, open_session
from twin.commands.common import help_text, load_params
from twin.errors import InputError
from twin.server.shutdown import Shutdown, uvicorn_server

log = logging.getLogger("twin.server")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="the twin server: REST API, dashboard, 3D view, live twin",
                       **help_text(
        "The twin server in one process: the tower emulator (unless --no-emulator), the "
        "live twin of every car on the bus, identification runs, the 3D view and the REST "
        "API with the dashboard. The line 'dashboard: http://HOST:PORT/?token=TOKEN' on "
        "stderr says it is ready; SIGINT or SIGTERM stops every part.",
        "twin serve",
        "twin serve --no-viser --port 8001 --data-dir /tmp/twin-data"))
    p.add_argument("--config", metavar="TOML", help="server settings (config/server.toml)")
    p.add_argument("--host", help="HTTP bind address (default 127.0.0.1: loopback only)")
    p.add_argument("--port", type=int, help="HTTP port (default 8000)")
    p.add_argument("--viser-host", help="3D view bind address (default 127.0.0.1)")
    p.add_argument("--viser-port", type=int, help="3D view port (default 8080)")
    p.add_argument("--no-viser", action="store_true", help="no 3D view")
    p.add_argument("--token", help="API token (default: [http] token, $TWIN_TOKEN, or new)")
    p.add_argument("--data-dir", help="recordings and parameter versions (default twin-data)")
    p.add_argument("--max-upload-bytes", type=int, metavar="B",
                   help="largest upload accepted (default [http] max_upload_bytes)")
    p.add_argument("--params", metavar="TOML", help="parameter set to start from")
    p.add_argument("--scenario", help="embedded emulator's scenario (default demo)")
    p.add_argument("--plant", choices=("native", "mujoco"), default=None,
                   help="embedded emulator's plant (default: the scenario's [plant] model)")
    p.add_argument("--emulator-speed", type=float, metavar="X",
                   help="embedded emulator's speed, times real time (default 1)")
    p.add_argument("--emulator-cars", type=int, default=1, metavar="N",
                   help="cars the embedded emulator plays (default 1)")
    p.add_argument("--no-emulator", action="store_true",
                   help="do not start the emulator: follow a tower (or emulator) on the bus")
    p.add_argument("--no-bus", action="store_true", help="no zenoh session at all")
    p.add_argument("--cars", metavar="KEYEXPR", help="cars to follow (default multi/*/*)")
    p.add_argument("--worker", action="store_true",
                   help="be one of the twin workers on the bus (twin live --worker): follow "
                        "only the server's share of the cars (default: [live] worker)")
    p.add_argument("--bus", metavar="TOML", help="bus settings (default config/bus.toml)")
    p.add_argument("--hub", metavar="ENDPOINT", help="hub endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--log-level", default="warning",
                   choices=("debug", "info", "warning", "error"))
    p.set_defaults(func=run)


def settings(args: argparse.Namespace) -> dict:
    """config/server.toml with the command line's overrides."""
    from twin.server.config import load_config
    cfg = load_config(args.config)
    overrides = {("http", "host"): args.host, ("http", "port"): args.port,
                 ("viser", "host"): args.viser_host, ("viser", "port"): args.viser_port,
                 ("http", "token"): args.token, ("storage", "data_dir"): args.data_dir,
                 ("embedded", "scenario"): args.scenario,
                 ("embedded", "emulator_speed"): args.emulator_speed,
                 ("live", "cars"): args.cars,
                 ("http", "max_upload_bytes"): args.max_upload_bytes}
    for (section, key), value in overrides.items():
        if value is not None:
            cfg[section][key] = value
    cfg["embedded"]["plant"] = getattr(args, "plant", None)  # passed on as --plant
    if args.no_emulator or args.no_bus:
        cfg["embedded"]["emulator"] = False
    if getattr(args, "worker", False):
        cfg["live"]["worker"] = True
    for section, key in (("http", "port"), ("viser", "port")):
        if not 0 <= cfg[section][key] <= 65535:
            raise InputError(f"--{key if section == 'http' else 'viser-port'} "
                             f"{cfg[section][key]}: not a TCP port")
    if cfg["http"]["max_upload_bytes"] <= 0:
        raise InputError("--max-upload-bytes must be > 0")
    if cfg["embedded"]["emulator_speed"] <= 0:
        raise InputError("--emulator-speed must be > 0")
    return cfg


def start_emulator(cfg: dict, hub: str, bus_toml: str | None, cars: int) -> subprocess.Popen:
    """The tower emulator in its own process; it is the hub the server connects to."""
    cmd = [sys.executable, "-m", "twin.cli", "emulate", "--scenario",
           cfg["embedded"]["scenario"], "--speed", str(cfg["embedded"]["emulator_speed"]),
           "--hub", hub]
    if cars != 1:
        cmd += ["--cars", str(cars)]
    if cfg["embedded"].get("plant"):
        cmd += ["--plant", cfg["embedded"]["plant"]]
    if bus_toml:
        cmd += ["--bus", bus_toml]
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)


def _die_with_parent() -> None:
    """In the child: SIGTERM when the server dies, even by SIGKILL (Linux prctl)."""
    try:
        import ctypes
        import signal
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:  # not Linux: the finally block of run() still stops it
        pass


def start_viser(state, cfg: dict, no_viser: bool) -> None:
    if no_viser:
        return
    import viser

    from twin.server.scene_driver import SceneDriver
    server = viser.ViserServer(host=cfg["viser"]["host"], port=cfg["viser"]["port"],
                               verbose=False)
    host = cfg["viser"]["host"]
    state.viser_url = f"http://{'127.0.0.1' if host == '0.0.0.0' else host}:{server.get_port()}"
    state.deflection_scale = cfg["scene"]["deflection_scale"]
    state.scene = SceneDriver(server, state, cfg["scene"])


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from twin.ident.config import load_config as load_ident_config
    from twin.server.app import create_app
    from twin.server.state import build_state, resolve_token

    logging.basicConfig(level=args.log_level.upper(), format="%(name)s: %(message)s")
    cfg = settings(args)
    token, fresh = resolve_token(cfg["http"]["token"], os.environ.get("TWIN_TOKEN"))
    initial = load_params(args)
    # without --params the set in force before a restart stays in force
    state = build_state(cfg, token, Path(cfg["storage"]["data_dir"]), initial,
                        keep_active=args.params is None)
    state.bus_wanted = not args.no_bus
    bus = load_bus_config(args.bus).with_hub(args.hub)
    stop = Shutdown(cfg["shutdown"])
    stop.install()  # before the first part starts: a signal during start-up stops it too
    emulator = None
    try:
        if cfg["embedded"]["emulator"]:
            emulator = EmulatorSupervisor(
                lambda: start_emulator(cfg, bus.hub, args.bus, args.emulator_cars),
                cfg["supervision"])
            state.emulator = stop.emulator = emulator
            emulator.start()
        if not args.no_bus and not stop.requested:
            attach_bus(state, bus, cfg, load_ident_config())
        if not stop.requested:
            start_viser(state, cfg, args.no_viser)
        app = create_app(state)
        from twin.server.routes.gap import GapService
        app.state.gap = GapService(state.state_dir / "gap_last.json")  # kept over restarts
        server = uvicorn_server(uvicorn.Config(
            app, host=cfg["http"]["host"], port=cfg["http"]["port"], log_level=args.log_level,
            ws="websockets-sansio",
            timeout_graceful_shutdown=cfg["shutdown"]["http_connections_s"]))
        stop.server = server
        if not stop.requested:
            threading.Thread(target=announce, args=(server, cfg, token, fresh, state),
                             daemon=True).start()
            server.run()
            stop.http_done()
    finally:
        stop_parts(stop, state, emulator)
    stop.finish()  # leaves the process
    return 0


def stop_parts(stop: Shutdown, state, emulator) -> None:
    """Every part but the HTTP server, in turn, within what is left of the deadline: the
    runs first (a live run publishes its abort on the bus), the emulator last (the hub
    of the others' sessions)."""
    if emulator is not None:
        emulator.stopping()  # its end from here on is no death to restart after
    if state.ident is not None:
        stop.part("identification runs", lambda: state.ident.close(timeout_s=stop.remaining()))
    if state.live is not None:
        drain_s = stop.settings["live_drain_s"]
        twin = state.worker or state.live  # a worker leaves the set first
        stop.part("live twin", lambda: twin.close(drain_s=min(drain_s, stop.remaining())))
    if state.remote_outputs is not None:
        stop.part("other workers' outputs", state.remote_outputs.close)
    if state.recordings.active is not None:
        stop.part("recorder", state.recordings.stop)
    if state.scene is not None:
        stop.part("3D view", state.scene.close)
    if state.session is not None:
        stop.part("zenoh session", state.session.close)
    if emulator is not None:
        # SIGTERM, and SIGKILL in time for the kill to land before the deadline
        margin_s = stop.settings["emulator_kill_margin_s"]
        if not stop.part("emulator", lambda: emulator.stop(max(0.0, stop.remaining()
                                                                - margin_s))):
            emulator.kill_now()


class EmulatorSupervisor:
    """The embedded emulator's process, started again whenever it ends while the server
    runs: after ``emulator_restart_initial_s``, doubled after every death in a row up to
    ``emulator_restart_max_s``, and back to the first wait once a process has run
    ``emulator_restart_reset_s``. ``restarts`` and ``last_exit_code`` are counted for
    ``/api/health``."""

    def __init__(self, start, settings: dict):
        self._start = start  # () -> subprocess.Popen
        self.initial_s = settings["emulator_restart_initial_s"]
        self.max_s = settings["emulator_restart_max_s"]
        self.reset_s = settings["emulator_restart_reset_s"]
        self.proc: subprocess.Popen | None = None
        self.state = "starting"  # running | restarting | stopped
        self.restarts = 0
        self.last_exit_code: int | None = None
        self.last_error: str | None = None
        self.started_s = 0.0
        self.next_start_s: float | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._watch, name="emulator-watch",
                                        daemon=True)

    def start(self) -> None:
        """The first process (here, so a command that cannot start fails the server)."""
        self.proc = self._start()
        self.started_s = time.monotonic()
        self.state = "running"
        self._thread.start()

    @property
    def up(self) -> bool:
        return self.state == "running"

    @property
    def running_s(self) -> float:
        """Wall time since the running process was started."""
        return time.monotonic() - self.started_s

    def describe(self) -> str:
        if self.state == "running" and not self.restarts:
            return "running"
        if self.state == "running":
            return (f"running (restarted {self.restarts} time(s), last exit code "
                    f"{self.last_exit_code})")
        if self.state == "restarting":
            wait = max(0.0, (self.next_start_s or 0.0) - time.monotonic())
            why = (f"exited with code {self.last_exit_code}" if self.last_error is None
                   else f"could not start ({self.last_error})")
            return f"{why}, restarting in {wait:.1f} s"
        return self.state

    def _watch(self) -> None:
        delay = self.initial_s
        while True:
            proc = self.proc
            code = proc.wait() if proc is not None else None
            if self._stop.is_set():
                return
            ran_s = time.monotonic() - self.started_s
            if ran_s >= self.reset_s:
                delay = self.initial_s
            if proc is not None:
                self.last_exit_code, self.last_error = code, None
            self.next_start_s = time.monotonic() + delay
            self.state = "restarting"
            log.error("the embedded emulator %s after %.1f s: restarting it in %.1f s",
                      f"exited with code {code}" if proc is not None
                      else f"could not start ({self.last_error})", ran_s, delay)
            if self._stop.wait(delay):
                return
            with self._lock:
                if self._stop.is_set():
                    return
                try:
                    self.proc = self._start()
                except OSError as exc:
                    self.proc, self.last_error = None, str(exc)
                self.started_s = time.monotonic()
                self.restarts += 1
                if self.proc is not None:
                    self.state = "running"
                    log.warning("the embedded emulator restarted (restart %d, pid %d)",
                                self.restarts, self.proc.pid)
            delay = min(2.0 * delay, self.max_s)

    def stopping(self) -> None:
        """The server stops: an end from now on is not restarted."""
        with self._lock:
            self._stop.set()

    def stop(self, timeout_s: float) -> None:
        """SIGTERM, and SIGKILL if it has not ended within ``timeout_s``."""
        self.stopping()
        self.state = "stopped"
        proc = self.proc
        if proc is None:
            return
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            log.error("stop: the embedded emulator (pid %d) did not end within %.2f s of "
                      "SIGTERM: SIGKILL", proc.pid, timeout_s)
            proc.kill()
            proc.wait()

    def kill_now(self) -> None:
        """SIGKILL without a lock (from a signal handler or the stop's watchdog)."""
        self._stop.set()
        proc = self.proc
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(OSError):
                proc.kill()


def attach_bus(state, bus, cfg: dict, ident_cfg: dict) -> None:
    from twin.live import params_bus
    from twin.live.params_bus import ParamsAnnouncer
    from twin.live.runner import LiveTwin
    from twin.server.ident_runs import IdentRunManager
    from twin.server.run_store import RunStore
    state.session = open_session(bus, is_hub=False)
    from twin.live.fleet import FleetWatch
    state.fleet = FleetWatch(state.session, outputs=False)
    # every worker on the bus runs the set in force here, this server's own among them
    state.params_announcer = ParamsAnnouncer(state.session, state.params)
    if cfg["live"]["worker"]:
        from twin.live.worker import Worker
        state.worker = Worker(state.session, cfg["live"]["cars"], state.params.params,
                              on_output=state.hub.on_output)
        state.live = state.worker.twin
    else:
        state.live = LiveTwin(state.session, cfg["live"]["cars"], state.params.params,
                              on_output=state.hub.on_output)
        state.live.params_identity = params_bus.identity(state.params.params,
                                                         state.params.active)
        state.params.on_change(
            lambda params: state.live.set_params(params, state.params.active))
    from twin.server.remote_outputs import RemoteOutputs
    state.hub.follow(state.live, state.worker, state.fleet)
    state.remote_outputs = RemoteOutputs(state.session, state.hub, cfg["live"]["remote_poll_s"],
                                         cfg["live"]["remote_ring_batches"])
    state.ident = IdentRunManager(state.session, lambda: state.params.params, ident_cfg,
                                  state.recordings.dir, cfg["ident_runs"],
                                  store=RunStore(state.state_dir / "runs"))


def announce(server, cfg: dict, token: str, fresh: bool, state) -> None:
    """Print the dashboard's address once uvicorn listens (the port may have been 0)."""
    while not server.started:
        if server.should_exit:
            return
        time.sleep(0.02)
    port = server.servers[0].sockets[0].getsockname()[1]
    host = cfg["http"]["host"]
    shown = "127.0.0.1" if host == "0.0.0.0" else host
    if fresh:
        print("twin serve: a fresh API token (set [http] token or TWIN_TOKEN to keep one)",
              file=sys.stderr)
    print(f"twin serve: API http://{shown}:{port}/docs, 3D view {state.viser_url or 'off'}",
          file=sys.stderr)
    print(f"dashboard: http://{shown}:{port}/?token={token}", file=sys.stderr, flush=True)
