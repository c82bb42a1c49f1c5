"""The dashboard in a real browser: Debian's headless Chromium driven by Playwright
against a real ``twin serve`` (embedded emulator, scenario ``standstill``, 5 x real time).

What each test checks:
- the dashboard loads, every tab fills from the API, with no console error, no uncaught
  page error and no error box shown; the token moves from the address to localStorage;
- the live plot moves: the last time value of the plotted data grows over a few seconds,
  and the twin's prediction is plotted beside the measurement;
- an identification run started from the page's form finishes and its Bode plot holds
  measured and fitted series; "adopt" makes a new parameter version;
- the 3D view renders: the viser canvas inside the iframe is not blank (several distinct
  colours, no single colour covering it);
- the comfort panel rates the live car's last seconds and an uploaded EVA-625 export
  (the README's A95 figures);
- without the token a change is refused with the token banner, a wrong token gets the
  server's 401 and the same banner, and a parameter edit the server refuses (422) shows
  its reason while the set in force stays;
- the gap panel diagnoses a recording uploaded from the page (the ``fig6_cabin_mode``
  scenario): verdict, a heatmap cell per axis and band (with the "after the fix"
  toggle), ranking rows, the per-axis NRMSE, and a signals plot with the measured, twin
  and twin-plus-effect series; the live car's last window is diagnosed from the same
  form; a file it cannot use shows the server's 422 in the panel.

Screenshots go to ``tests/artifacts/`` (not in git).
"""

from __future__ import annotations

import re
import time

import pytest
from browser_helpers import (
    CHROMIUM,
    CHROMIUM_ARGS,
    REPO,
    Console,
    artifact,
    chromium_available,
    image_stats,
    visible_error_lines,
)
from server_helpers import ServedTwin, scenario_recording

from twin.procs import wait_for

_missing = chromium_available()
pytestmark = [pytest.mark.skipif(_missing is not None, reason=_missing or ""),
              pytest.mark.browser, pytest.mark.integration]

VIEWPORT = {"width": 1440, "height": 960}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with ServedTwin(tmp_path_factory.mktemp("twin-data"), scenario="standstill",
                    speed=2.0) as srv:
        yield srv


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, request):
    """A fresh context (empty localStorage) per test; a screenshot is kept at the end."""
    from playwright.sync_api import Error as PlaywrightError

    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    pg.set_default_timeout(20_000)
    pg.console = Console(pg)
    yield pg
    try:  # a keepsake, not a check: a page busy rendering in software may not deliver it
        pg.screenshot(path=str(artifact(f"{request.node.name}-end.png")), full_page=True,
                      timeout=15_000)
    except PlaywrightError as exc:
        print(f"no end screenshot of {request.node.name}: {exc.message.splitlines()[0]}")
    finally:
        context.close()


def open_dashboard(page, server, tab: str | None = None):
    # on localhost, while viser is on 127.0.0.1: two sites, so Chromium runs viser's
    # WebGL in a renderer of its own, and the dashboard's page answers while SwiftShader
    # draws the scene on the CPU (in one renderer it held the page for over 20 s)
    url = server.dashboard_url.replace("://127.0.0.1:", "://localhost:", 1)
    page.goto(url + (f"#{tab}" if tab else ""))
    page.wait_for_selector("body[data-ready=true]")
    # a car appears once the emulator's data reaches the twin
    page.wait_for_selector("#car-list li[data-car]", timeout=60_000)


def click_tab(page, tab: str):
    page.click(f"#tabs a[data-tab={tab}]")
    page.wait_for_selector(f"#tab-{tab}:not([hidden])")


def test_dashboard_loads_without_console_errors(page, server):
    open_dashboard(page, server)
    con = page.console

    # the token went from the address into localStorage, and out of the address bar
    assert page.evaluate("localStorage.getItem('twin-token')") == server.token
    assert "token=" not in page.url
    assert page.text_content("#token-button") == "token: set"
    page.wait_for_selector("#server-status[data-state=ok]")

    # the car list shows health figures
    car = page.locator("#car-list li[data-car]").first
    assert car.get_attribute("data-car")
    assert "latency" in car.inner_text()

    page.screenshot(path=str(artifact("dashboard-live.png")))

    click_tab(page, "comfort")
    page.wait_for_function("document.querySelector('#comfort-car').options.length > 0")
    page.screenshot(path=str(artifact("dashboard-comfort.png")))

    click_tab(page, "ident")
    page.wait_for_function("document.querySelector('#ident-car').options.length > 0")
    page.screenshot(path=str(artifact("dashboard-ident.png")))

    click_tab(page, "gap")
    page.wait_for_function("document.querySelector('#gap-recording').options.length > 0")
    assert page.get_attribute("#gap-result", "data-state") == "empty"

    click_tab(page, "params")
    page.wait_for_function("document.querySelectorAll('#params-table tbody tr').length > 10")
    page.wait_for_function("document.querySelectorAll('#versions-table tbody tr').length > 0")
    page.wait_for_function("document.querySelectorAll('#modes-table tbody tr').length > 0")
    sources = set(page.eval_on_selector_all("#params-table .badge",
                                            "b => b.map(x => x.dataset.source)"))
    assert {"table1", "chosen"} <= sources
    page.screenshot(path=str(artifact("dashboard-params.png")), full_page=True)

    click_tab(page, "recordings")
    page.wait_for_function("document.querySelector('#rec-status').dataset.state !== undefined")
    page.screenshot(path=str(artifact("dashboard-recordings.png")))

    click_tab(page, "live")
    time.sleep(2.0)  # a few stream messages and polls more

    assert visible_error_lines(page) == []
    assert page.locator(".toast[data-kind=error]").count() == 0
    con.assert_clean()


def test_live_plot_moves(page, server):
    open_dashboard(page, server, "live")
    page.wait_for_function("Number(document.querySelector('#live-plots').dataset.points) > 10",
                           timeout=30_000)
    t1 = float(page.get_attribute("#live-plots", "data-last-t"))
    x1 = page.evaluate("window.twinLive.plots.mp.ax.scales.x.max")
    time.sleep(3.0)
    t2 = float(page.get_attribute("#live-plots", "data-last-t"))
    x2 = page.evaluate("window.twinLive.plots.mp.ax.scales.x.max")
    assert t2 > t1 + 1.0, (t1, t2)  # sensor time, 5 x real time
    assert x2 > x1, "the plot's window did not move"

    # every axis plots the measurement and the twin's prediction
    for axis in ("ax", "ay", "az"):
        n_meas, n_pred, n_res = page.evaluate(
            """a => { const d = window.twinLive.plots.mp[a].data;
                      const r = window.twinLive.plots.res[a].data;
                      const n = xs => xs.filter(v => v !== null && Number.isFinite(v)).length;
                      return [n(d[1]), n(d[2]), n(r[1])]; }""", axis)
        assert n_meas > 10 and n_pred > 10 and n_res > 10, (axis, n_meas, n_pred, n_res)
    # a resting cabin IMU reads about +9.81 m/s^2 on z
    az = page.evaluate("window.twinLive.plots.mp.az.data[1].filter(v => v !== null)")
    assert 9.0 < sum(az) / len(az) < 10.6
    # "remove g" takes g from the set in force, not a number of the page's own
    from twin import params as params_mod
    g = params_mod.load()["gravity.g_m_per_s2"]
    page.wait_for_function(f"document.querySelector('#live-gravity-g').textContent"
                           f".includes('{g:g}')", timeout=10_000)
    page.check("#live-gravity")
    page.wait_for_function("""() => { const d = window.twinLive.plots.mp.az.data;
        const m = d[1].filter(v => v !== null), p = d[2].filter(v => v !== null);
        const mean = xs => xs.reduce((a, b) => a + b, 0) / xs.length;
        return m.length > 10 && Math.abs(mean(m)) < 0.8 && Math.abs(mean(p)) < 0.8; }""",
                           timeout=10_000)
    page.uncheck("#live-gravity")
    assert page.get_attribute("#live-stream-status", "data-state") == "ok"
    page.screenshot(path=str(artifact("live-plot.png")))
    page.console.assert_clean()


def test_identification_run_from_the_page(page, server):
    open_dashboard(page, server, "ident")
    page.wait_for_function("document.querySelector('#ident-car').options.length > 0")
    page.select_option("#ident-actuator", "1")
    page.check("input[name=ident-fmode][value=list]")
    page.fill("#ident-frequencies", "5.5, 9.5")
    page.fill("#ident-amplitude", "200")
    page.select_option("#ident-source", "live")
    page.click("#ident-start")

    page.wait_for_selector("#ident-run-panel:not([hidden])")
    progress = set()  # what the page showed while the run went on

    def ended():
        status = page.get_attribute("#ident-status", "data-status")
        progress.add(page.text_content("#ident-progress-text"))
        return status in ("done", "failed", "aborted") and status

    final = wait_for(ended, 180,
                     "the run to end", poll_s=0.25)
    if final != "done":
        pytest.fail(f"run ended {final}: {page.text_content('#ident-run-error')}\n"
                    f"server log:\n{server.log_tail()}")
    assert page.get_attribute("#ident-progress-text", "data-of") == "2"
    assert any(re.match(r"step [12] of 2 at \S+ Hz", p or "") for p in progress), progress

    bode = page.locator("#ident-bode")
    page.wait_for_function("Number(document.querySelector('#ident-bode').dataset.fittedPoints) > 0")
    series = bode.get_attribute("data-series").split(",")
    assert {"measured:ax", "measured:ay", "measured:az"} <= set(series), series
    assert {"fitted:ax", "fitted:ay", "fitted:az"} <= set(series), series
    assert int(bode.get_attribute("data-measured-points")) >= 3 * 2  # 3 channels x 2 steps
    assert int(bode.get_attribute("data-fitted-points")) >= 3 * 2
    # three panels: magnitude (log-log), the core's unwrapped phase and the coherence
    for box in ("#ident-bode-mag", "#ident-bode-phase", "#ident-bode-coh"):
        assert page.locator(f"{box} canvas").count() >= 1, box
    assert page.locator("#ident-bode-coh .u-title").text_content().startswith("coherence")
    assert bode.get_attribute("data-coherence-points") == "6"  # 3 channels x 2 steps
    assert bode.get_attribute("data-phase-source") == "core"
    run_id = page.get_attribute("#ident-run-panel", "data-run-id")
    run = page.request.get(f"{server.base}/api/ident/runs/{run_id}").json()
    (resp,) = [r for r in run["result"]["responses"] if r["actuator"] == 1]
    for ch in ("ax", "ay", "az"):  # the API's result: coherence 0..1, phase per step
        assert len(resp["coherence"][ch]) == len(resp["f_hz"]) == len(resp["phase_rad"][ch]) == 2
        assert all(0.0 <= c <= 1.0 for c in resp["coherence"][ch])
    assert page.locator("#ident-fit-params tbody tr").count() >= 3
    bode.screenshot(path=str(artifact("ident-bode.png")))

    # adopt: a new parameter version, listed by the API
    before = page.request.get(f"{server.base}/api/params/versions").json()
    assert page.is_enabled("#ident-adopt")
    page.click("#ident-adopt")
    page.wait_for_selector("#ident-adopt-result:not([hidden])")
    version = int(page.get_attribute("#ident-adopt-result", "data-version"))
    after = page.request.get(f"{server.base}/api/params/versions").json()
    assert len(after) == len(before) + 1
    assert any(v["version"] == version and v["active"] for v in after)
    page.screenshot(path=str(artifact("ident-run.png")), full_page=True)
    page.console.assert_clean()


def test_3d_view_renders(page, server):
    from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

    # a smaller window: SwiftShader renders WebGL on the CPU, and every screenshot
    # waits for a fresh frame
    page.set_viewport_size({"width": 1100, "height": 720})
    open_dashboard(page, server, "scene")
    page.wait_for_function("document.querySelector('#scene-frame').dataset.src !== ''")
    src = page.get_attribute("#scene-frame", "src")
    assert src and str(server.viser_port) in src
    frame = page.frame_locator("#scene-frame")
    frame.locator("canvas").first.wait_for(state="visible", timeout=30_000)
    viser = page.frame(url=lambda u: str(server.viser_port) in u)
    assert viser is not None

    # the WebGL canvas alone: viser's panels and notices hidden, so that they cannot
    # pass for a rendered scene
    hide = viser.add_style_tag(content="* { visibility: hidden !important; } "
                                       "canvas { visibility: visible !important; }")
    # a clip of the page, not an element screenshot: the element's "stable" check waits
    # for animation frames, which SwiftShader delivers slowly
    box = page.locator("#scene-frame").bounding_box()
    seen = []

    def rendered():
        try:
            png = page.screenshot(clip=box, timeout=30_000)
        except PlaywrightTimeoutError:  # no fresh frame yet: SwiftShader is slow
            return False
        st = image_stats(png)
        seen.append(st)
        ok = st["colours"] >= 4 and st["dominant_share"] < 0.97 and st["luminance_std"] > 2.0
        return ok and png

    try:
        png = wait_for(rendered, 120,
                       "a non-blank 3D view", poll_s=1.0)
    finally:
        if seen:
            print("3D view pixels:", seen[-1])
    artifact("scene-canvas.png").write_bytes(png)
    assert seen[-1]["pixels"] > 100_000, seen[-1]
    hide.evaluate("e => e.remove()")  # the end screenshot shows viser's panels again
    page.console.assert_clean()


def test_a_recording_plays_back_in_the_3d_view(page, server):
    """Record the bus (over the API), then play it from the recordings table."""
    assert server.client.post("/api/recordings/start",
                              json={"name": "for-3d.mcap"}).status_code == 201
    time.sleep(2.0)
    assert server.client.post("/api/recordings/stop").status_code == 200
    open_dashboard(page, server, "recordings")
    page.click("#rec-table tr[data-name='for-3d.mcap'] button[data-play]")
    page.wait_for_selector("#scene-mode[data-mode=playback]", timeout=30_000)
    assert "for-3d.mcap" in page.text_content("#scene-mode")
    scene = server.anonymous.get("/api/scene").json()
    assert scene["mode"] == "playback" and scene["recording"] == "for-3d.mcap"
    # the click event itself: a click's "stable" check waits for animation frames, which
    # SwiftShader, busy playing the recording back, delivers slowly
    page.locator("#scene-live").dispatch_event("click")
    page.wait_for_selector("#scene-mode[data-mode=live]")
    assert server.anonymous.get("/api/scene").json()["mode"] == "live"
    page.console.assert_clean()


def test_comfort_panel_live_and_upload(page, server):
    open_dashboard(page, server, "comfort")
    car = page.locator("#car-list li[data-car]").first.get_attribute("data-car")
    # the live report needs some seconds of data: ask the API (outside the page) first
    wait_for(lambda: page.request.get(f"{server.base}/api/comfort",
                                        params={"car": car, "window_s": "10"}).ok, 60,
             "enough live data for a comfort report", poll_s=1.0)
    page.fill("#comfort-window", "10")
    page.click("#comfort-live-run")
    page.wait_for_selector("#comfort-result[data-state=report]")
    for axis in ("x", "y", "z"):
        a95 = page.text_content(f"#comfort-axes tr[data-axis={axis}] td[data-field=a95_pkpk]")
        assert float(a95) >= 0.0
        assert page.locator(f"#comfort-axes tr[data-axis={axis}] .band-name").text_content()

    # the EVA-625 export of the README: A95 peak-to-peak 0.059 (x), 0.067 (y), 0.134 (z)
    eva = next((REPO / "tests" / "data" / "eva625").iterdir())
    page.set_input_files("#comfort-file", str(eva))
    page.click("#comfort-upload-run")
    page.wait_for_function(
        "(n) => document.querySelector('#comfort-result').dataset.state === 'report' && "
        "document.querySelector('#comfort-result').textContent.includes(n)", arg=eva.name)
    got = {a: page.text_content(f"#comfort-axes tr[data-axis={a}] td[data-field=a95_pkpk]")
           for a in ("x", "y", "z")}
    assert got == {"x": "0.059", "y": "0.067", "z": "0.134"}, got
    assert "barely perceptible" in page.text_content("#comfort-axes tr[data-axis=z] .band-name")
    page.screenshot(path=str(artifact("comfort-upload.png")), full_page=True)
    page.console.assert_clean()


def test_token_and_refusals_are_shown(page, server):
    page.goto(server.base + "/#params")  # no ?token=: this browser has none
    page.wait_for_selector("body[data-ready=true]")
    assert page.text_content("#token-button") == "token: none"
    page.wait_for_function("document.querySelectorAll('#params-table tbody tr').length > 10")
    version = page.request.get(f"{server.base}/api/params").json()["version"]
    key = "bodies.sledge.mass_kg"

    def edit(value: str):
        page.click(f"#params-table tr[data-key='{key}'] button[data-edit]")
        page.fill(f"#params-table tr[data-key='{key}'] textarea", value)
        page.keyboard.press("Enter")
        page.fill("#params-note", "browser test")
        page.click("#params-save")

    edit("-5")  # no token: refused in the page, the banner says why
    page.wait_for_selector("#auth-banner:not([hidden])")
    assert "no token" in page.text_content("#auth-banner")
    assert "not authorised" in page.text_content("#params-error")

    page.fill("#auth-token-input", "not-the-token")
    page.click("#auth-form button[type=submit]")
    page.wait_for_selector("#auth-banner", state="hidden")
    page.click("#params-save")  # a wrong token: the server's 401
    page.wait_for_selector("#auth-banner:not([hidden])")
    assert "refused the token" in page.text_content("#auth-banner")

    page.fill("#auth-token-input", server.token)
    page.click("#auth-form button[type=submit]")
    page.click("#params-save")  # the right token, a value the server refuses: 422
    page.wait_for_function(
        "document.querySelector('#params-error').textContent.includes('refused')")
    reason = page.text_content("#params-error")
    assert "mass" in reason, reason
    page.screenshot(path=str(artifact("params-refused.png")))
    assert page.request.get(f"{server.base}/api/params").json()["version"] == version
    # 401 and 422 answers are logged by Chromium as failed resources; nothing else may be
    others = [e for e in page.console.errors if "Failed to load resource" not in e]
    assert not others, others


def test_gap_diagnosis_of_an_uploaded_recording(page, server, tmp_path):
    rec = scenario_recording(tmp_path / "gap-structural.csv", "fig6_cabin_mode", 40.0)
    open_dashboard(page, server, "recordings")
    page.set_input_files("#rec-file", str(rec))
    page.click("#rec-upload")
    page.wait_for_selector("#rec-table tr[data-name='gap-structural.csv']", timeout=60_000)

    click_tab(page, "gap")
    page.wait_for_function("[...document.querySelector('#gap-recording').options]"
                           ".some(o => o.value === 'gap-structural.csv')")
    page.select_option("#gap-recording", "gap-structural.csv")
    page.click("#gap-run")
    page.wait_for_selector("#gap-status[data-state=warn]")  # running, with elapsed time
    page.wait_for_selector("#gap-result[data-state=result]", timeout=240_000)
    assert visible_error_lines(page) == []
    result = page.evaluate("window.twinGap.result")

    verdict = page.get_attribute("#gap-verdict", "data-verdict")
    assert verdict == result["verdict"] and verdict
    assert page.text_content("#gap-description").strip() == result["description"]
    # the heatmap: one cell per axis and band, coloured by share
    n_cells = 6 * len(result["map"]["bands_hz"])
    assert page.get_attribute("#gap-map", "data-mode") == "before"
    assert int(page.get_attribute("#gap-map", "data-cells")) == n_cells
    assert page.locator("#gap-map rect[data-axis]").count() == n_cells
    fills = set(page.eval_on_selector_all("#gap-map rect[data-axis]",
                                          "rs => rs.map(r => r.getAttribute('fill'))"))
    assert len(fills) >= 3, fills
    page.locator("#gap-map").screenshot(path=str(artifact("gap-map.png")))
    page.check("#gap-map-after")
    page.wait_for_selector("#gap-map[data-mode=after]")
    assert page.locator("#gap-map rect[data-axis]").count() == n_cells
    # the ranking, best first, and the figures per axis
    ranked = page.eval_on_selector_all("#gap-ranking tbody tr",
                                       "rs => rs.map(r => r.dataset.effect)")
    assert ranked == [x["effect"] for x in result["ranking"]] and ranked
    for axis in ("ax", "ay", "az", "gx", "gy", "gz"):
        cell = page.text_content(f"#gap-nrmse tr[data-axis={axis}] td[data-field=nrmse_before]")
        assert float(cell) >= 0
    # the signals plot: measured, twin and twin plus the effect, drawn
    box = page.locator("#gap-signals")
    assert box.get_attribute("data-series") == "measured,twin,twin_plus_effect"
    points = int(box.get_attribute("data-points"))
    assert points == len(result["signals"]["t_s"]) > 100
    lengths = page.evaluate("window.twinGap.plot.data.map(c => c.filter(v => v !== null).length)")
    assert lengths == [points] * 4, lengths
    assert page.locator("#gap-signals canvas").count() >= 1
    st = image_stats(box.screenshot(path=str(artifact("gap-signals.png"))))
    assert st["colours"] >= 4 and st["dominant_share"] < 0.97, st
    page.locator("#tab-gap").screenshot(path=str(artifact("gap-result.png")))

    # the live car's last 20 s (the standstill car: most likely at the noise floor)
    page.check("input[name=gap-source][value=live]")
    page.wait_for_selector("#gap-window:visible")
    page.fill("#gap-window", "20")
    page.click("#gap-run")
    page.wait_for_function("(window.twinGap.result || {source: ''}).source.startsWith('live')",
                           timeout=240_000)
    page.wait_for_selector("#gap-result[data-state=result]")
    assert visible_error_lines(page) == []
    live = page.evaluate("window.twinGap.result")
    assert live["server"]["request"]["live"]["window_s"] == 20
    assert page.get_attribute("#gap-verdict", "data-verdict") == live["verdict"]
    assert page.locator("#gap-ranking tbody tr").count() == len(live["ranking"])
    page.locator("#tab-gap").screenshot(path=str(artifact("gap-live.png")))

    # a file the diagnosis cannot use (no sledge IMU): the server's 422, in the panel
    eva = next((REPO / "tests" / "data" / "eva625").iterdir())
    files = {"file": (eva.name, eva.read_bytes(), "text/plain")}
    assert server.client.post("/api/recordings", files=files).status_code == 201
    click_tab(page, "recordings")
    page.click(f"#rec-table tr[data-name='{eva.name}'] button[data-gap]")
    page.wait_for_selector("#tab-gap:not([hidden])")
    page.wait_for_selector("#gap-error:not([hidden])", timeout=60_000)
    assert "refused" in page.text_content("#gap-error")
    assert eva.name in page.text_content("#gap-error")
    assert page.get_attribute("#gap-result", "data-state") == "result"  # the last one stays
    others = [e for e in page.console.errors if "Failed to load resource" not in e]
    assert not others, others
