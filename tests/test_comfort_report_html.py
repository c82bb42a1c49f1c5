"""``twin comfort FILE --report OUT.html``: one printable, self-contained HTML file whose
ISO 18738-1 table holds the values of ``twin comfort --json``."""

import base64
import json
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
EVA = ROOT / "tests" / "data" / "eva625" / "2024F1447R01.txt"


class _Cells(HTMLParser):
    """The ``data-key`` / ``data-value`` pairs and the image sources of a page."""

    def __init__(self):
        super().__init__()
        self.values, self.images, self.external = {}, [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "data-key" in a:
            self.values[a["data-key"]] = json.loads(a["data-value"])
        if tag == "img":
            self.images.append(a["src"])
        if tag in ("link", "script", "iframe") or (tag == "img" and not
                                                    a["src"].startswith("data:")):
            self.external.append((tag, a))


def _twin(*args):
    return subprocess.run([sys.executable, "-m", "twin.cli", "comfort", str(EVA), *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)


def _lookup(d: dict, key: str):
    for part in key.split("."):
        d = d[int(part)] if isinstance(d, list) else d[part]
    return d


def test_report_table_equals_the_json(tmp_path):
    out = tmp_path / "ride.html"
    p = _twin("--report", str(out), "--json")
    assert p.returncode == 0, p.stderr
    want = json.loads(p.stdout)
    text = out.read_text(encoding="utf-8")
    cells = _Cells()
    cells.feed(text)
    # every metric of the JSON's vibration, motion and boundaries is in the table
    keys = ([f"{a}.{k}" for a in "xyz" for k in ("max_pkpk", "a95_pkpk", "rms_w", "n_pkpk")]
            + [f"{a}.window_s.{i}" for a in "xyz" for i in (0, 1)]
            + [f"motion.{k}" for k in want["motion"] if k != "direction"]
            + [f"boundaries.{k}" for k in want["boundaries"]])
    assert set(keys) <= set(cells.values), set(keys) - set(cells.values)
    for k in keys:
        assert cells.values[k] == _lookup(want, k), k  # the same number, not a rounding
    # the printed figures are those values rounded
    x_max = want["x"]["max_pkpk"]
    assert f'data-value="{x_max!r}">{x_max:.4f}<' in text
    # self-contained and printable: no outside resources, inline PNG plots, A4 print CSS
    assert cells.external == []
    assert len(cells.images) == 2
    for src in cells.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert re.search(r"@page\s*\{[^}]*size:\s*A4", text)
    assert "@media print" in text


def test_report_into_a_missing_folder_is_exit_2(tmp_path):
    p = _twin("--report", str(tmp_path / "missing-folder" / "ride.html"))
    assert p.returncode == 2
    assert "does not exist" in p.stderr and "missing-folder" in p.stderr
