"""The compiled model's cache is keyed by the hash of every compiled source, so an edit of
one of them (the model a stepper calls, the layout's indices) can never run stale code."""

from __future__ import annotations

import os
import re
from pathlib import Path

import twin

ROOT = Path(twin.__file__).resolve().parent
JIT = re.compile(r"@(numba\.)?njit|@(numba\.)?jit\b")


def test_every_compiled_source_is_in_the_hash():
    compiled = {p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.py")
                if JIT.search(p.read_text())}
    # the layout's constants are compiled into every function that indexes P, U or Y
    assert compiled | {"model/layout.py"} <= set(twin._COMPILED_SOURCES), \
        compiled - set(twin._COMPILED_SOURCES)


def test_the_cache_directory_follows_the_sources(tmp_path, monkeypatch):
    copy = tmp_path / "twin"
    for name in twin._COMPILED_SOURCES:
        (copy / name).parent.mkdir(parents=True, exist_ok=True)
        (copy / name).write_bytes((ROOT / name).read_bytes())
    (copy / "__init__.py").write_bytes((ROOT / "__init__.py").read_bytes())
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    namespace: dict = {"__file__": str(copy / "__init__.py"), "__name__": "twin_copy"}
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    exec(compile((copy / "__init__.py").read_text(), "twin_copy", "exec"), namespace)
    first = os.environ["NUMBA_CACHE_DIR"]
    assert first.startswith(str(tmp_path / "cache"))
    edited = copy / "model" / "multibody.py"
    edited.write_text(edited.read_text() + "\n# an edit\n")
    assert namespace["_numba_cache_dir"]() != first
