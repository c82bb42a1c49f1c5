"""Helpers of the browser tests: a real ``twin serve`` subprocess, Debian's headless
Chromium driven by Playwright, console collection and a pixel check of screenshots.

Never ``playwright install``: the tests use the system browser (``/usr/bin/chromium``,
or ``$TWIN_CHROMIUM``).
"""

from __future__ import annotations

import io
import os
import shutil
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "tests" / "artifacts"
CHROMIUM = os.environ.get("TWIN_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    # every site in a renderer of its own (see test_browser.open_dashboard)
    "--site-per-process",
]


def artifact(name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS / name


def chromium_available() -> str | None:
    """None when the browser tests can run, else the reason they cannot. Where they must
    run (``TWIN_REQUIRE_BROWSER=1``, set by ``.ci/run``) a missing browser fails them."""
    reason = _browser_missing()
    if reason and os.environ.get("TWIN_REQUIRE_BROWSER") == "1":
        raise RuntimeError(f"browser tests required but cannot run: {reason}")
    return reason


def _browser_missing() -> str | None:
    if not (Path(CHROMIUM).is_file() or shutil.which(CHROMIUM)):
        return f"no Chromium at {CHROMIUM} (apt-get install chromium, or set TWIN_CHROMIUM)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright (Python) is not installed"
    return None


class Console:
    """Console messages of type error and uncaught page errors of one page."""

    def __init__(self, page) -> None:
        self.errors: list[str] = []
        self.messages: list[str] = []
        page.on("console", self._console)
        page.on("pageerror", lambda exc: self.errors.append(f"pageerror: {exc}"))

    def _console(self, msg) -> None:
        loc = msg.location or {}
        where = f" ({loc.get('url', '')}:{loc.get('lineNumber', '')})" if loc else ""
        text = f"console.{msg.type}: {msg.text}{where}"
        self.messages.append(text)
        if msg.type == "error":
            self.errors.append(text)

    def assert_clean(self) -> None:
        assert not self.errors, "errors in the browser console:\n" + "\n".join(self.errors)


def visible_error_lines(page) -> list[str]:
    """Texts of the dashboard's error boxes that are shown (failed API calls land there)."""
    return page.eval_on_selector_all(
        ".error-line:not([hidden])", "els => els.map(e => (e.id || '?') + ': ' + e.textContent)")


def image_stats(png: bytes) -> dict:
    """Colour statistics of a screenshot: distinct colours (4 bits per channel) that
    cover at least 0.2 % of the pixels, the share of the most common one, and the spread
    of the luminance."""
    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)
    q = (img >> 4).reshape(-1, 3)
    codes = (q[:, 0] << 8) | (q[:, 1] << 4) | q[:, 2]
    counts = np.bincount(codes, minlength=4096)
    n = codes.size
    lum = 0.299 * img[..., 0] + 0.587 * img[..., 1] + 0.114 * img[..., 2]
    return {"pixels": int(n), "colours": int((counts >= 0.002 * n).sum()),
            "dominant_share": float(counts.max() / n), "luminance_std": float(lum.std())}
