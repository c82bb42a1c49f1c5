"""docker/: what can be checked without a Docker engine (none runs on the development
machines).

The compose file parses; the router is the ``eclipse/zenoh`` image at a pinned release,
the same as the eclipse-zenoh Python package the image installs; every command of the
twin image parses with the real ``twin`` argument parser; the published ports are those
of config/server.toml and the router's; the Dockerfile's stages (a builder makes the
wheel from all it needs, the image installs it), base, ports and COPY sources;
the .dockerignore; and the emulator service's command really runs as a zenoh client of
a router (a ``twin router`` on loopback standing in for the eclipse/zenoh container).
"""

from __future__ import annotations

import json
import re
import shlex
import threading
import time
import tomllib
from collections import Counter
from pathlib import Path

import pytest
import yaml
from packaging.specifiers import SpecifierSet
from packaging.version import Version
from path_helpers import cleanup, free_port, twin

from twin.bus.session import load_bus_config, open_session
from twin.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"
COMPOSE = DOCKER / "compose.yaml"
DOCKERFILE = DOCKER / "Dockerfile"
TWIN_SERVICES = ("emulator", "twin", "worker")
ZENOH_IMAGE = "eclipse/zenoh"


# ---- reading the files ------------------------------------------------------------------

def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def service(name: str) -> dict:
    return compose()["services"][name]


def command_argv(svc: dict) -> list[str]:
    cmd = svc["command"]
    return shlex.split(cmd) if isinstance(cmd, str) else [str(c) for c in cmd]


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) in order, continuation lines joined, comments dropped."""
    out, pending = [], ""
    for raw in DOCKERFILE.read_text().splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        word, _, rest = (pending + line).partition(" ")
        out.append((word.upper(), rest.strip()))
        pending = ""
    return out


def instructions(name: str) -> list[str]:
    return [args for word, args in dockerfile_instructions() if word == name]


def stages() -> list[tuple[str, list[tuple[str, str]]]]:
    """(the FROM arguments, the stage's instructions) of each build stage, in order."""
    out: list[tuple[str, list[tuple[str, str]]]] = []
    for word, args in dockerfile_instructions():
        if word == "FROM":
            out.append((args, []))
        else:
            assert out, f"{word} before the first FROM"
            out[-1][1].append((word, args))
    return out


def stage_words(stage, name: str) -> list[str]:
    return [args for word, args in stage[1] if word == name]


def copy_words(args: str) -> list[str]:
    return shlex.split(args)


def dockerfile_arg(name: str) -> str:
    for args in instructions("ARG"):
        key, _, value = args.partition("=")
        if key == name:
            return value
    raise AssertionError(f"no ARG {name} in {DOCKERFILE}")


def copy_sources(copies: list[str] | None = None) -> list[str]:
    """The build context's paths the COPY instructions read (``COPY --from`` reads a
    stage, not the context)."""
    sources = []
    for args in instructions("COPY") if copies is None else copies:
        words = copy_words(args)
        if any(w.startswith("--from=") for w in words):
            continue
        words = [w for w in words if not w.startswith("--")]
        sources += words[:-1]  # the last one is the destination
    return sources


def wheel_inputs() -> set[str]:
    """What building the wheel reads: the build files, the readme, the package and the
    folders MANIFEST.in grafts (setup.py copies them into the wheel)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    grafts = {line.split()[1] for line in (ROOT / "MANIFEST.in").read_text().splitlines()
              if line.startswith("graft ")}
    return {"pyproject.toml", "setup.py", "MANIFEST.in", project["readme"], "twin", *grafts}


def server_ports() -> tuple[int, int]:
    cfg = tomllib.loads((ROOT / "config" / "server.toml").read_text())
    return cfg["http"]["port"], cfg["viser"]["port"]


def published(svc: dict) -> list[tuple[int, int]]:
    """(host port, container port) of each "[ip:]host:container" entry."""
    pairs = []
    for entry in svc.get("ports", []):
        host, container = str(entry).rsplit(":", 2)[-2:]
        pairs.append((int(host), int(container.split("/")[0])))
    return pairs


def endpoint_port(endpoint: str) -> tuple[str, int]:
    m = re.fullmatch(r"tcp/([^:]+):(\d+)", endpoint)
    assert m, f"not a tcp endpoint: {endpoint!r}"
    return m.group(1), int(m.group(2))


def parse_twin_command(argv: list[str]):
    """The real ``twin`` parser; a usage error fails the test with argparse's message."""
    try:
        return build_parser().parse_args(argv)
    except SystemExit as exc:
        raise AssertionError(f"`twin {' '.join(argv)}` does not parse (exit {exc.code})") \
            from None


def zenoh_python_requirement() -> SpecifierSet:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    for dep in deps:
        if dep.startswith("eclipse-zenoh"):
            return SpecifierSet(dep[len("eclipse-zenoh"):])
    raise AssertionError("eclipse-zenoh is not a dependency in pyproject.toml")


# ---- compose ----------------------------------------------------------------------------

def test_compose_has_the_four_services():
    assert set(compose()["services"]) == {"router", *TWIN_SERVICES}


def test_router_is_eclipse_zenoh_pinned_to_the_image_python_release():
    image, _, tag = service("router")["image"].partition(":")
    assert image == ZENOH_IMAGE
    assert re.fullmatch(r"\d+\.\d+\.\d+", tag), f"pin a release, not {tag!r}"
    assert Version(tag).major == 1
    assert Version(tag) in zenoh_python_requirement()
    assert dockerfile_arg("ZENOH_VERSION") == tag


def test_router_listens_on_its_published_port():
    argv = command_argv(service("router"))
    listen = argv[argv.index("--listen") + 1]
    host, port = endpoint_port(listen)
    assert host == "0.0.0.0"
    assert published(service("router")) == [(port, port)]


@pytest.mark.parametrize("name", TWIN_SERVICES)
def test_twin_services_build_the_one_image(name):
    svc = service(name)
    assert (DOCKER / svc["build"]["context"] / svc["build"]["dockerfile"]).resolve() \
        == DOCKERFILE.resolve()
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert svc["image"] == f"multi-twin:{version}"


@pytest.mark.parametrize("name", TWIN_SERVICES)
def test_twin_service_commands_parse_with_the_twin_parser(name):
    argv = command_argv(service(name))
    args = parse_twin_command(argv)
    assert callable(args.func)
    assert args.command == {"emulator": "emulate", "twin": "serve", "worker": "live"}[name]


@pytest.mark.parametrize("name", TWIN_SERVICES)
def test_twin_services_reach_the_router_as_clients(name):
    argv = command_argv(service(name))
    hub = argv[argv.index("--hub") + 1]
    host, port = endpoint_port(hub)
    assert host == "router"
    assert port == published(service("router"))[0][1]
    bus = load_bus_config(ROOT / argv[argv.index("--bus") + 1])
    assert bus.mode == "client"
    assert bus.hub == hub


def test_twin_server_listens_on_all_interfaces_and_follows_the_emulator():
    """Inside a container 127.0.0.1 is the container's own: both the API and the 3D
    view must bind every interface to be reachable through the published ports."""
    args = parse_twin_command(command_argv(service("twin")))
    assert (args.host, args.viser_host) == ("0.0.0.0", "0.0.0.0")
    assert args.no_emulator


def test_the_server_and_the_scaled_workers_share_the_cars():
    """The server is a worker, so alone it follows every car; the worker service
    (``--scale worker=N``) starts with none and follows the same cars' key expression."""
    server = parse_twin_command(command_argv(service("twin")))
    worker = parse_twin_command(command_argv(service("worker")))
    assert server.worker and worker.worker
    assert server.cars == worker.cars
    assert service("worker")["deploy"]["replicas"] == 0


def test_dockerfile_default_command_serves_on_all_interfaces():
    args = parse_twin_command(json.loads(instructions("CMD")[-1]))
    assert (args.command, args.host, args.viser_host) == ("serve", "0.0.0.0", "0.0.0.0")


def test_twin_publishes_the_ports_of_server_toml():
    http, viser = server_ports()
    assert sorted(published(service("twin"))) == sorted([(http, http), (viser, viser)])


def test_twin_keeps_its_data_in_a_volume():
    svc = service("twin")
    argv = command_argv(svc)
    data_dir = argv[argv.index("--data-dir") + 1]
    mounts = {m.split(":")[1]: m.split(":")[0] for m in svc["volumes"]}
    assert mounts[data_dir] in compose()["volumes"]


# ---- Dockerfile ---------------------------------------------------------------------------

def test_dockerfile_base_image():
    """A builder stage and the image, both on the same Python."""
    bases = [args.split()[0] for args in instructions("FROM")]
    assert bases == ["python:3.11-slim"] * 2
    assert instructions("FROM")[0].split()[1:] == ["AS", "builder"]


def test_dockerfile_exposes_the_ports_of_server_toml():
    exposed = sorted(int(p) for args in instructions("EXPOSE") for p in args.split())
    assert exposed == sorted(server_ports())


def test_every_copy_source_exists_and_is_not_ignored():
    ignored = dockerignore()
    for src in copy_sources():
        assert (ROOT / src).exists(), src
        assert src not in ignored and src.split("/")[0] not in ignored, src


def test_dockerfile_runs_twin_as_a_non_root_user():
    users = instructions("USER")
    assert users and users[-1] not in ("root", "0")
    assert json.loads(instructions("ENTRYPOINT")[-1]) == ["twin"]


def test_every_copy_from_names_an_earlier_stage():
    names = []
    for stage in stages():
        for args in stage_words(stage, "COPY"):
            for word in copy_words(args):
                if word.startswith("--from="):
                    assert word.split("=", 1)[1] in names, args
        names += stage[0].split()[2:]  # "IMAGE AS NAME"


def test_builder_builds_the_wheel_from_everything_it_needs():
    builder = stages()[0]
    runs = " ".join(stage_words(builder, "RUN"))
    assert re.search(r"pip wheel (--no-deps )?--wheel-dir /wheels \.$", runs), runs
    missing = wheel_inputs() - set(copy_sources(stage_words(builder, "COPY")))
    assert not missing, f"the builder stage does not copy {sorted(missing)}"


def test_image_installs_the_wheel_not_the_checkout():
    """The image runs the installed wheel (config/ and web/ inside it), as a user's
    `pip install` would: no editable install, no copy of the sources."""
    image = stages()[-1]
    runs = " ".join(stage_words(image, "RUN"))
    assert re.search(r"pip install \S+\.whl ", runs), runs
    assert "eclipse-zenoh==${ZENOH_VERSION}" in runs
    assert not re.search(r"pip install.* (-e|--editable) ", runs)
    copied = {src.split("/")[0] for src in copy_sources(stage_words(image, "COPY"))}
    assert not copied & {"twin", "config", "web", "pyproject.toml"}, copied
    assert any(w.startswith("--from=builder") for args in stage_words(image, "COPY")
               for w in copy_words(args))


# ---- .dockerignore ------------------------------------------------------------------------

def dockerignore() -> set[str]:
    lines = (ROOT / ".dockerignore").read_text().splitlines()
    return {ln.strip().rstrip("/") for ln in lines if ln.strip() and not ln.startswith("#")}


def test_dockerignore_keeps_local_state_out_of_the_build_context():
    assert {".venv", "twin-data", "tests/artifacts"} <= dockerignore()


# ---- the emulator service's command, for real ---------------------------------------------

@pytest.mark.integration
def test_emulator_command_runs_as_a_client_of_a_router():
    """The compose emulator command, with the router's endpoint swapped for a loopback
    `twin router`: its five streams reach another client of that router."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    argv = command_argv(service("emulator"))
    argv[argv.index("--hub") + 1] = endpoint
    counts: Counter = Counter()
    lock = threading.Lock()

    def on_sample(sample):
        with lock:
            counts[str(sample.key_expr)] += 1

    router = em = session = None
    try:
        router = twin("router", "--listen", endpoint)
        router.wait_line("twin router:")
        session = open_session(load_bus_config(ROOT / "docker" / "bus.toml")
                               .with_hub(endpoint))
        sub = session.declare_subscriber("multi/**", on_sample)
        em = twin(*argv, "--duration", 2, "--speed", 2, "--json")
        summary = em.json(timeout_s=60)
        time.sleep(0.3)
        sub.undeclare()
    finally:
        if session is not None:
            session.close()
        cleanup(em, router)
    assert summary["messages"] == 5 * 200
    assert len(counts) == 5
    assert sum(counts.values()) >= 0.9 * summary["messages"]  # joined at its start
