"""``/docs`` (Swagger UI) and ``/redoc`` in headless Chromium with every request to
another host refused, as on a tower network without internet: both pages draw the API's
operations from the vendored scripts (``web/vendor/``), with no error on the console."""

from __future__ import annotations

from urllib.parse import urlsplit

import pytest
from browser_helpers import CHROMIUM, CHROMIUM_ARGS, Console, chromium_available
from server_helpers import ServedTwin

_missing = chromium_available()
pytestmark = [pytest.mark.skipif(_missing is not None, reason=_missing or ""),
              pytest.mark.browser, pytest.mark.integration]

# what each page draws for one operation once it has read /openapi.json
PAGES = {"/docs": ".opblock-summary-path", "/redoc": "[data-section-id^='tag/']"}


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    with ServedTwin(tmp_path_factory.mktemp("docs"), scenario="standstill",
                    viser=False) as s:
        yield s


@pytest.mark.parametrize("path", list(PAGES))
def test_the_api_pages_work_offline(served, path):
    from playwright.sync_api import sync_playwright
    own = urlsplit(served.url).netloc
    refused = []

    def only_own_host(route):
        if urlsplit(route.request.url).netloc == own:
            route.continue_()
        else:
            refused.append(route.request.url)
            route.abort()

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            console = Console(page)
            page.route("**/*", only_own_host)
            page.goto(served.url + path)
            page.wait_for_selector(PAGES[path], timeout=60_000)
            drawn = page.locator(PAGES[path]).count()
        finally:
            browser.close()
    assert drawn >= 7, (path, drawn)  # one per tag at least
    assert refused == [], refused
    # the one thing the pages' policy blocks (twin.server.docs.POLICY): ReDoc's logo
    blocked_logo = [e for e in console.errors if "Content Security Policy" in e
                    and "https://cdn.redoc.ly/redoc/logo-mini.svg" in e]
    assert [e for e in console.errors if e not in blocked_logo] == [], console.errors
