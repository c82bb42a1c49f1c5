"""The core (model, sim, comfort, ident, gap) is plain numpy/scipy: a notebook imports it
without the bus, the server or the 3D view.

Two checks: every library module of the core imported in a fresh interpreter leaves
zenoh, fastapi, uvicorn, viser and the runtime packages unloaded; and no import
statement in those modules, also inside a function, names them. A package's command
line (``cli.py``, ``accuracy_cli.py``) and its speed bench (``bench.py``) stand around
the core and are left out of the first check: they may drive a plant of ``twin.tower``
and print, but the second holds them too.
"""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest
from path_helpers import ENV, ROOT

CORE = ("model", "sim", "comfort", "ident", "gap")
FORBIDDEN = ("zenoh", "fastapi", "uvicorn", "viser", "starlette", "twin.bus", "twin.live",
             "twin.server", "twin.record.recorder")


def _modules(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / "twin" / package).glob("*.py"))


def _library(path: Path) -> bool:
    return not path.name.endswith("cli.py") and path.name != "bench.py"


def _imported_names(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.append((node.lineno, node.module))
    return names


def _forbidden(name: str) -> bool:
    return any(name == f or name.startswith(f + ".") for f in FORBIDDEN)


def test_no_core_module_names_the_bus_the_server_or_the_3d_view():
    found = [f"{path.relative_to(ROOT)}:{line}: {name}"
             for package in CORE for path in _modules(package)
             for line, name in _imported_names(path) if _forbidden(name)]
    assert not found, "\n".join(found)


@pytest.mark.integration
def test_importing_the_core_loads_none_of_them():
    modules = [f"twin.{package}" + ("" if p.stem == "__init__" else f".{p.stem}")
               for package in CORE for p in _modules(package) if _library(p)]
    script = (f"import importlib, json, sys\n"
              f"for m in {modules!r}:\n"
              f"    importlib.import_module(m)\n"
              f"print(json.dumps(sorted(sys.modules)))\n")
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    loaded = [m for m in json.loads(r.stdout) if _forbidden(m)]
    assert len(modules) > 40 and not loaded, loaded
