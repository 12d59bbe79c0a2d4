"""The console in a real browser: Playwright driving Debian's chromium headless (software WebGL
through SwiftShader), against a real uvicorn console and real controller and plant processes on
a private loopback bus. Screenshots go to test-artifacts/ (set UVMS_DOCS_SCREENSHOT=1 to also
refresh docs/console.png).

Every page logs in through the login page (the known users of ``ConsoleSystem.USERS``); the
operator ``op`` takes control on its page, and the tests command the robot through that page
(its controls, or its own request wrapper ``window.uvms.api`` for the set-up steps), because the
pilot lease belongs to the page's session and client id.

Needs ``/usr/bin/chromium`` (Debian's ``chromium`` package; Playwright's own browser downloads are
not used); skipped with that reason without it.
"""

from __future__ import annotations

import io
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "server"))

from console_helpers import ROOT, started_system  # noqa: E402

CHROMIUM = os.environ.get("UVMS_CHROMIUM", "/usr/bin/chromium")
# SwiftShader for WebGL (the 3D view) only: the pages' 2D canvases (the plots) rasterised by Skia
# on the CPU directly, not through an emulated GPU (measured: a third page's console loaded in 29 s
# instead of 58 s with two others open)
ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-accelerated-2d-canvas", "--disable-gpu-rasterization",
        "--disable-background-networking", "--disable-component-update", "--no-first-run", "--disable-sync"]
ARTIFACTS = ROOT / "test-artifacts"
#: the lockstep plant at most half real time (``uvms sim --max-speed``): the loop, the console and
#: chromium share 2 cores, and a loop running flat out starved the pages (a third page's console
#: loaded in 12 s capped, 29 s not); every wait here is on the event, so only wall time changes
BROWSER_MAX_SPEED = 0.5
#: the pilot lease (--lease-s): longer than the default 3 s because a screenshot of the page with
#: the 3D view (WebGL in software) holds the page's main thread, and so its heartbeats, for several
#: seconds on this shared 2-core machine (the heartbeat comes from the main thread on purpose: a
#: frozen page must not keep control); a lapse disarms the robot, the tool leaves the panel
LEASE_S = 15.0
#: the bound on a wait for a page's event: it only ends a hang
CEILING_S = 120.0
CEILING_MS = int(CEILING_S * 1e3)

# Outside CI a machine without chromium skips these; in CI (CI=true) a missing browser must fail.
pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists() and not os.environ.get("CI"),
                                reason=f"no chromium at {CHROMIUM} (apt-get install -y chromium)")


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    # a takeover request waits 60 s for its answer: a picture of it can take 15 s on a busy machine;
    # no recording (no test here reads one: tests/server/test_server_api.py does) to spare the CPU
    with started_system(tmp_path_factory.mktemp("browser"), scenario="tank", viser=True, record=False,
                        lease_s=LEASE_S, takeover_s=60.0, max_speed=BROWSER_MAX_SPEED) as s:
        yield s


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


#: pages opened by the tests (one browser context each: its own cookies, its own session)
PAGES: dict[str, object] = {}


def open_page(browser, system, name: str, *, with_3d: bool = False, password: str | None = None,
              height: int = 1000):
    """A new browser context logged in as ``name`` through the login page, on the console.
    Without ``with_3d`` the 3D view's requests are refused (the pages besides the operator's do not
    need it, and software WebGL is the shared CPU's largest cost)."""
    ctx = browser.new_context(viewport={"width": 1600, "height": height})
    if not with_3d:
        ctx.route("**/viser/**", lambda route: route.abort())
    pg = ctx.new_page()
    pg.set_default_timeout(CEILING_MS)
    pg.errors = []
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    login(pg, system, name, password)
    return pg


def login(pg, system, name: str, password: str | None = None) -> None:
    pg.goto(system.url + "/login.html")
    pg.fill("#login-user", name)
    pg.fill("#login-pass", password if password is not None else system.users[name][1])
    pg.click("#login-submit")
    # the console's address (its page's modules, plots and 3D view then load: checked below)
    pg.wait_for_url(lambda u: u.rstrip("/") == system.url, timeout=CEILING_MS, wait_until="commit")
    wait_js(pg, f"window.uvms && window.uvms.me.user === {name!r} && window.uvms.cols !== null"
                " && document.querySelector('#me-user').textContent === " + repr(name), CEILING_S,
            f"{name} on the console")


def ensure_control(pg) -> None:
    if not js(pg, "window.uvms.holding"):
        take_control(pg)


def take_control(pg) -> None:
    pg.click("#take-control")
    try:
        wait_js(pg, "window.uvms.holding", CEILING_S, "control granted")
    except AssertionError:
        raise AssertionError(f"control not granted: {pg.locator('#control-result').inner_text()!r}, "
                             f"in control: {pg.locator('#st-pilot').inner_text()!r}") from None


@pytest.fixture(scope="module")
def page(system, browser):
    """The operator op's page, logged in through the login page; it takes control in the tests
    that need it (ensure_control); its 3D view is on only for the tests that look at it (view_3d):
    on the shared machine software WebGL starves the console server, and a lease that lapses
    disarms the robot (the tool leaves the panel and the next arm has to approach it again)."""
    pg = open_page(browser, system, "op", with_3d=True)
    view_3d(pg, False)
    PAGES["op"] = pg
    yield pg
    PAGES.clear()


@pytest.fixture
def view_off_after(page):
    """The op page's 3D view off after the test, passed or failed: a software-rendered view left on
    takes the shared CPU from every later test."""
    yield
    try:
        view_3d(page, False)
    except Exception:  # noqa: BLE001 - the page itself may be what failed
        pass


def js(page, expr: str):
    return page.evaluate(f"() => {expr}")


def wait_js(page, expr: str, timeout_s: float = 20.0, what: str = ""):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = js(page, expr)
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"not reached in {timeout_s} s: {what or expr}")


def shot(page, name: str, **kw) -> Path:
    p = ARTIFACTS / name
    page.screenshot(path=str(p), timeout=90_000, **kw)
    return p


def page_op(page, name: str) -> int:
    """An op sent through the page's own wrapper (its session, client id, lease); the HTTP status."""
    return js(page, f"window.uvms.api('POST', '/api/ops', {{op: {name!r}, by: window.uvms.me.user}}).then(r => r.status)")


def page_reference(page, body: dict) -> dict:
    import json

    return js(page, f"window.uvms.api('POST', '/api/reference', {json.dumps(body)})"
                    ".then(r => ({status: r.status, data: r.data}))")


#: s of failed re-arms before settle() restarts the robot: after a breach the disarmed vehicle
#: drifts (no station keeping yet), and from far off the approach keeps failing
RESTART_AFTER_S = 45.0


def settle(system, page, timeout_s: float = 240.0) -> None:
    """Armed and tracking with small position errors (a latched breach is reset and re-armed),
    commanded from the page that holds control (taken again if a starved machine let it lapse: the
    tests of the lease are elsewhere). When that fails for RESTART_AFTER_S, the robot is restarted
    (ConsoleSystem.restart_robot): the tests here are about the console, not about recovering a
    drifted vehicle (tests/integration/test_recovery.py is)."""
    deadline = time.monotonic() + timeout_s
    restart_at = time.monotonic() + RESTART_AFTER_S
    while time.monotonic() < deadline:
        if time.monotonic() > restart_at:  # left breached and drifted by an earlier test: a fresh run
            system.restart_robot()
            restart_at = deadline
        ensure_control(page)
        st = system.status()
        if st["controller_state"] == "approach":  # an arm without contact approaches the panel first
            time.sleep(0.5)
            continue
        if st["controller_state"] != "armed" or st["breach"]:
            page_op(page, "reset")
            page_op(page, "arm")
            time.sleep(0.5)
            continue
        ok = js(page, """(() => { const c = window.uvms.cols; const n = c && c.t.length;
            if (!n || !window.uvms.status || window.uvms.status.controller_state !== 'armed') return false;
            const k = n - 1; const f = (i) => Math.abs(c.e[i][k]) / Math.max(c.hi[i][k], -c.lo[i][k]);
            return f(1) < 0.3 && f(2) < 0.3; })()""")
        if ok:
            return
        time.sleep(0.5)
    raise AssertionError(f"the controller did not settle: {system.status()}")


def click_send(system, page, attempts: int = 4) -> None:
    """Send the page's trajectory form; the armed controller refuses a start outside its envelope,
    which a starved machine (a stale tool position at the server) brings about: settle, send again."""
    for _ in range(attempts):
        page.click("#traj-send")
        wait_js(page, "!document.querySelector('#traj-result').textContent.includes('sending')", CEILING_S, "an answer")
        text = page.locator("#traj-result").inner_text()
        if "new reference" in text:
            return
        assert "envelope" in text, f"not accepted: {text}"
        settle(system, page)
    raise AssertionError(f"not accepted: {text}")


def hold_here(system, page) -> list[float]:
    """Hold the target where the tool is (the scenario's sine keeps it moving) and settle there."""
    for _ in range(5):  # the armed controller refuses a start outside its envelope: a loaded
        settle(system, page)  # machine may hand the server a stale tool position; try again
        tool = js(page, "window.uvms.tool")
        r = page_reference(page, {"path": {"type": "waypoints", "points_m": [[round(tool[1], 4), round(tool[2], 4)]],
                                           "speed_mps": 0.02}, "from_tool": True, "by": "op"})
        if r["status"] == 200 and r["data"]["accepted"]:
            break
        time.sleep(1.0)
    assert r["status"] == 200 and r["data"]["accepted"], r
    time.sleep(2.0)
    settle(system, page)
    return js(page, "window.uvms.target")


# ------------------------------------------------------------------------------------------------
# logging in


def test_a_wrong_password_shows_the_error_and_stays_out(system, browser):
    ctx = browser.new_context(viewport={"width": 1000, "height": 800})
    try:
        pg = ctx.new_page()
        pg.goto(system.url + "/")  # not logged in: the console sends us to the login page
        pg.wait_for_url("**/login.html", timeout=30_000)
        pg.fill("#login-user", "op")
        pg.fill("#login-pass", "not-the-password")
        pg.click("#login-submit")
        wait_js(pg, "document.querySelector('#login-result').classList.contains('bad')", CEILING_S, "the error")
        text = pg.locator("#login-result").inner_text()
        assert "try again" in text.lower(), text
        assert pg.url.endswith("/login.html")
        assert pg.evaluate("() => fetch('/api/session').then(r => r.status)") == 401
        assert pg.evaluate("() => fetch('/api/status').then(r => r.status)") == 401
        shot(pg, "login-refused.png")
    finally:
        ctx.close()


# ------------------------------------------------------------------------------------------------
# the operator's console


def test_the_3d_canvas_renders(system, page):
    """The view stays on for the next test (the click on the panel), which turns it off after it:
    a software-rendered scene takes a minute or two to build on this machine."""
    from PIL import Image

    view_3d(page, True)  # a few frames of the scene; viser's notice about software WebGL dismissed
    wait_js(page, "!!document.querySelector('#view3d').contentDocument.querySelector('canvas')")
    # a picture of the frame's box: a locator's screenshot waits for the element to be "stable"
    # over animation frames, which a software-rendered view holds back
    box = page.locator("#view3d").bounding_box()
    # the canvas is there before viser's scene has reached it (its nodes come over viser's own
    # websocket, then a software-rendered frame): pictures until the scene is drawn, to a ceiling
    deadline = time.monotonic() + 240.0
    while True:
        png = page.screenshot(clip=box, timeout=240_000)
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
        # not a blank canvas: many distinct colours (hull, panel, arm, grid, background)
        colours = len(np.unique(img.reshape(-1, 3).astype(np.uint8), axis=0))
        if (img.std() > 10 and colours > 50) or time.monotonic() > deadline:
            break
        time.sleep(2.0)
    (ARTIFACTS / "view3d.png").write_bytes(png)
    assert img.std() > 10 and colours > 50, (img.std(), colours)
    size = js(page, "(() => { const cs = [...document.querySelector('#view3d').contentDocument.querySelectorAll('canvas')];"
                    " const c = cs.sort((a, b) => b.width * b.height - a.width * a.height)[0];"
                    " return [c.width, c.height]; })()")
    assert size[0] > 200 and size[1] > 200


def test_a_click_on_the_panel_in_the_3d_view_adds_a_waypoint(system, page, view_off_after):
    """A click on the panel in viser's canvas: the scene's click handler intersects the ray with
    the panel plane, the pick arrives with the frames, the page adds it as a waypoint and previews.
    The camera faces the panel (the preset) so that screen right is +y and screen down is +z."""
    if js(page, "!document.querySelector('#view3d').src.includes('/viser/')"):
        view_3d(page, True)
    page.click("#wp-clear")
    page.click("[data-cam=panel]")
    # the camera's move reaches a software-rendered (paced) view late: click the centre until a
    # pick comes back, which shows the camera faces the panel, then start from an empty list
    box = page.locator("#view3d").bounding_box()
    for attempt in range(6):
        page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        try:
            wait_js(page, "window.uvms.waypoints.length > 0", 30, "a first pick on the panel")
            break
        except AssertionError:
            if attempt == 5:
                raise
    wait_js(page, "(() => { document.querySelector('#wp-clear').click(); return window.uvms.waypoints.length === 0; })()",
            60, "the waypoints cleared")
    n0 = js(page, "window.uvms.waypoints.length")
    seq0 = js(page, "window.uvms.pickedSeq")
    picks = []
    for dx, dy in ((0, 0), (40, 0), (0, -40)):  # the centre, right of it, above it
        box = page.locator("#view3d").bounding_box()
        page.mouse.click(box["x"] + box["width"] / 2 + dx, box["y"] + box["height"] / 2 + dy)
        wait_js(page, f"window.uvms.waypoints.length === {n0 + len(picks) + 1}", CEILING_S, "the picked waypoint on the page")
        picks.append(js(page, "window.uvms.waypoints[window.uvms.waypoints.length - 1]"))
    assert js(page, "window.uvms.pickedSeq") >= seq0 + 3
    (y0, z0), (y1, z1), (y2, z2) = picks
    for y, z in picks:  # on the panel (1 m x 1 m about the origin)
        assert abs(y) <= 0.5 and abs(z) <= 0.5, picks
    # facing the panel, screen right is +y and screen up is -z (40 px: some 0.2 m at 1.6 m)
    assert y1 - y0 > 0.08 and abs(z1 - z0) < 0.03, picks
    assert z0 - z2 > 0.08 and abs(y2 - y0) < 0.03, picks
    assert np.allclose(js(page, "window.uvms.waypoints"), picks, atol=1e-4)
    wait_js(page, "document.querySelector('#traj-result').textContent.includes('preview')", CEILING_S, "the preview")
    assert js(page, "window.uvms.previewPts.length") > 10
    page.click("#wp-clear")
    page.click("[data-cam=side]")
    view_3d(page, False)


def view_3d(page, on: bool) -> None:
    """The 3D view on (for a picture) or off: software WebGL takes the shared CPU from the console
    server, whose lease and frames the other tests watch."""
    if not on:
        page.evaluate("() => { document.querySelector('#view3d').src = 'about:blank'; }")
        return
    page.evaluate("() => { document.querySelector('#view3d').src = '/viser/'; }")
    # software WebGL builds viser's scene in single tasks of 10-20 s on a loaded machine: a ceiling
    # on a hang, not a timing (viser's own notices are hidden by the page, web/js/scene.js)
    page.frame_locator("#view3d").locator("canvas").first.wait_for(state="visible", timeout=240_000)


def test_the_console_loads_with_every_link_up(system, page):
    assert "uvms console" in page.title()
    ensure_control(page)
    wait_js(page, "document.querySelector('#link-browser').classList.contains('up')", what="browser-server up")
    for chip in ("#link-bus", "#link-controller", "#link-plant"):
        wait_js(page, f"document.querySelector('{chip}').classList.contains('up')", what=chip)
    wait_js(page, "document.querySelector('#st-state').textContent !== '?'")
    assert page.locator("#estop").is_visible()
    assert page.locator("#me-user").inner_text() == "op" and page.locator("#me-role").inner_text() == "operator"
    wait_js(page, "document.querySelector('#st-pilot').textContent === 'op (you)'", CEILING_S, "op shown in control")
    assert page.locator("#params tbody tr").count() >= 20  # every live parameter, with its unit
    assert page.locator("tr[data-key='performance.position.rho_inf'] td").nth(2).inner_text() == "m"
    # the pilot has every command control but the ones for taking control and the admin's
    off = js(page, "[...document.querySelectorAll('[data-cmd]')].filter(e => e.disabled && !e.hasAttribute('data-center'))"
                   ".map(e => e.dataset.cmd + ':' + (e.id || e.dataset.key))")
    assert sorted({x.split(":")[0] for x in off}) == ["admin", "force", "take"], off
    assert page.locator("#admin").is_hidden()
    wait_js(page, "window.uvms.heartbeats > 4", CEILING_S, "heartbeats on the websocket")
    assert not page.errors, page.errors


def test_the_force_plot_updates(system, page):
    n0 = int(page.locator("#plot-force").get_attribute("data-n") or 0)
    s0 = js(page, "window.uvms.samples")
    wait_js(page, f"+document.querySelector('#plot-force').dataset.n > {n0 + 20}", CEILING_S, "the force plot's data grows")
    wait_js(page, f"window.uvms.samples > {s0 + 20}", CEILING_S, "samples keep arriving")
    pts = int(page.locator("#plot-force").get_attribute("data-points"))
    assert 0 < pts <= 2400  # a bounded window
    t = js(page, "window.uvms.cols.t.slice(-50)")
    assert all(b > a for a, b in zip(t, t[1:]))  # source time, in order
    # the redraw rate: 30 Hz at most, slowed (never below 2 Hz) when a redraw is costly (web/js/main.js)
    assert 2.0 <= js(page, "window.uvms.redrawHz") <= 30.0 + 1e-9


def test_a_new_trajectory_moves_the_target_then_the_tool(system, page):
    hold_here(system, page)
    tool = js(page, "window.uvms.tool")
    start = [round(tool[1], 4), round(tool[2], 4)]
    goal = [round(start[0] + 0.03, 4), start[1]]
    page.select_option("#traj-type", "waypoints")
    page.fill("#wp-speed", "0.03")
    page.fill("#wp-points", f"{goal[0]}, {goal[1]}")  # from the tool, wherever it is when sent
    page.click("#traj-preview")
    wait_js(page, "document.querySelector('#traj-result').textContent.includes('feasible')", CEILING_S, "preview")
    assert "ok" in page.locator("#traj-result").get_attribute("class")
    prev = js(page, "window.uvms.previewPts")
    # from the tool where the server saw it at the preview (it may have wandered a little since)
    assert prev[0] == pytest.approx(start, abs=0.015) and prev[-1] == pytest.approx(goal, abs=1e-6)
    click_send(system, page)
    # the target moves first (1 s of minimum-jerk motion), then the tool follows
    wait_js(page, f"Math.abs(window.uvms.target[0] - ({goal[0]})) < 1e-3", CEILING_S, "target at the goal")
    wait_js(page, f"window.uvms.tool[1] - ({tool[1]}) > 0.015", CEILING_S, "tool following")
    # the whole page in the viewport (plots off screen are not redrawn), for the picture
    page.set_viewport_size({"width": 1600, "height": 1620})
    time.sleep(1.0)
    assert js(page, "document.documentElement.scrollWidth") <= 1600  # no horizontal overflow
    shot(page, "trajectory.png")
    page.set_viewport_size({"width": 1600, "height": 1000})


def test_arrow_keys_jog_the_target(system, page):
    t0 = hold_here(system, page)
    page.click(".brand")  # focus on the page, not in a field (arrow keys in a field edit it)
    page.keyboard.press("ArrowRight")
    wait_js(page, f"Math.abs(window.uvms.target[0] - ({t0[0] + 0.005})) < 5e-4"
                  f" && Math.abs(window.uvms.target[1] - ({t0[1]})) < 5e-4", 15, "target 5 mm to +y")
    page.keyboard.press("ArrowDown")
    wait_js(page, f"Math.abs(window.uvms.target[1] - ({t0[1] + 0.005})) < 5e-4"
                  f" && Math.abs(window.uvms.target[0] - ({t0[0] + 0.005})) < 5e-4", 15, "then 5 mm to +z")
    wait_js(page, f"window.uvms.tool[1] - ({t0[0]}) > 0.003 && window.uvms.tool[2] - ({t0[1]}) > 0.003", 20,
            "the tool follows the jogged target")
    # in a field the arrow keys are the field's own
    page.click("#wp-speed")
    t1 = js(page, "window.uvms.target")
    jogs = js(page, "window.uvms.jogs")
    page.keyboard.press("ArrowUp")
    assert js(page, "window.uvms.jogs") == jogs
    assert js(page, "window.uvms.target") == pytest.approx(t1, abs=1e-4)
    page.click(".brand")


#: A standard-mapping gamepad the page reads through navigator.getGamepads (no real one here): the
#: test sets its stick and buttons as a pilot's hands would.
FAKE_PAD = """(() => {
  window.__pad = {id: "test pad (STANDARD GAMEPAD)", connected: true, mapping: "standard", axes: [0, 0, 0, 0],
                  buttons: Array.from({length: 17}, () => ({pressed: false, value: 0}))};
  Object.defineProperty(navigator, "getGamepads", {configurable: true, value: () => [window.__pad]});
  return true; })()"""


def test_a_gamepad_jogs_and_trims_the_force_only_with_the_dead_man_held(system, page):
    t0 = hold_here(system, page)
    js(page, FAKE_PAD)
    wait_js(page, "document.querySelector('#gamepad-status').textContent.includes('hold LB')", CEILING_S, "pad seen")
    jogs = js(page, "window.uvms.jogs || 0")
    hints = js(page, "window.uvms.gamepadHints || 0")
    js(page, "(() => { window.__pad.axes[0] = 1.0; return true; })()")  # stick right, no dead-man
    wait_js(page, f"(window.uvms.gamepadHints || 0) > {hints}", CEILING_S, "the dead-man hint")
    assert js(page, "window.uvms.jogs || 0") == jogs  # nothing sent
    js(page, "(() => { window.__pad.buttons[4].pressed = true; return true; })()")  # LB held: it jogs
    wait_js(page, f"window.uvms.target[0] - ({t0[0]}) > 0.004", CEILING_S, "the target jogged to +y")
    js(page, "(() => { window.__pad.axes[0] = 0; return true; })()")
    f0 = page_reference_force(system)
    # d-pad up: +0.1 N. The armed controller may refuse a step of f_d that would put the force
    # error outside its envelope now (its right: the page says why); the pilot presses again
    for _ in range(5):
        n = js(page, "window.uvms.jogs || 0")
        js(page, "(() => { window.__pad.buttons[12].pressed = true; return true; })()")
        wait_js(page, f"(window.uvms.jogs || 0) > {n}", CEILING_S, "the trim sent")
        js(page, "(() => { window.__pad.buttons[12].pressed = false; return true; })()")
        wait_js(page, "!document.querySelector('#traj-result').textContent.includes('sending')", CEILING_S,
                "the trim's answer")
        if abs(page_reference_force(system) - (f0 + 0.1)) < 1e-9:
            break
    else:
        raise AssertionError(f"the trim was refused five times: {page.locator('#traj-result').inner_text()!r}")
    js(page, "(() => { window.__pad.buttons[4].pressed = false; return true; })()")
    hold_here(system, page)  # back to a held target at the scenario's force for the tests after
    page_reference(page, {"path": {"type": "waypoints", "points_m": [js(page, "window.uvms.target")],
                                   "speed_mps": 0.02}, "force": {"type": "constant", "value_N": f0},
                          "from_tool": True, "by": "op"})
    assert not page.errors, page.errors


def page_reference_force(system) -> float:
    """The force reference in force (the console's), N."""
    return float(system.admin().get("/api/reference").json()["reference"]["force"]["value_N"])


def test_an_infeasible_parameter_is_refused_with_its_reason_and_nothing_changes(system, page):
    hold_here(system, page)
    before = system.admin().get("/api/params").json()["params"]
    key = "performance.position.rho_inf"
    box = page.locator(f"input[data-key='{key}']")
    box.fill("1e-7")
    page.click(f"button[data-apply='{key}']")
    wait_js(page, "document.querySelector('#params-result').textContent.includes('refused')", CEILING_S, "refusal")
    text = page.locator("#params-result").inner_text()
    assert "nothing changed" in text and ("envelope y" in text or "envelope z" in text), text
    assert "bad" in page.locator("#params-result").get_attribute("class")
    assert box.input_value() == str(before[key]).rstrip("0").rstrip(".") or float(box.input_value()) == before[key]
    assert system.admin().get("/api/params").json()["params"] == before
    page.locator("#params-result").scroll_into_view_if_needed()
    shot(page, "parameter-refused.png")


def test_a_circle_is_previewed_sent_and_the_target_follows_it(system, page, view_off_after):
    hold_here(system, page)
    tool = js(page, "window.uvms.tool")
    r, period = 0.02, 20.0
    page.select_option("#traj-type", "circle")
    assert page.locator("#cc-from-tool").is_checked()
    page.fill("#cc-r", str(r))
    page.fill("#cc-period", str(period))
    page.fill("#cc-phase", "0")
    page.select_option("#cc-dir", "ccw")
    page.fill("#cc-ramp", "2")
    assert page.locator("#cc-cy").is_disabled()  # computed from the tool
    page.click("#traj-preview")
    wait_js(page, "document.querySelector('#traj-result').textContent.includes('feasible')", CEILING_S, "preview")
    assert "ok" in page.locator("#traj-result").get_attribute("class"), page.locator("#traj-result").inner_text()
    prev = np.asarray(js(page, "window.uvms.previewPts"))
    centre = np.array([tool[1] - r, tool[2]])  # phase 0: the tool is at +y from the centre
    assert prev[0] == pytest.approx(tool[1:], abs=0.015)  # (where the server saw the tool)
    assert np.allclose(np.linalg.norm(prev - prev[0] + [r, 0], axis=1), r, atol=1e-6)  # a circle of radius r
    assert np.ptp(prev[:, 1]) == pytest.approx(2 * r, abs=1e-3)  # a whole revolution
    shot(page, "circle-preview.png")
    click_send(system, page)
    ref = system.admin().get("/api/reference").json()["reference"]["path"]
    assert ref["type"] == "circle" and ref["radius_m"] == pytest.approx(r) and ref["clockwise"] is False
    c = np.asarray(ref["center_m"])
    assert c == pytest.approx(centre, abs=0.015)
    # the target goes round the centre at the radius, counter-clockwise (theta decreasing) ...
    angles = []
    # a quarter turn of simulated time: a loaded machine runs the lockstep loop slower (a ceiling)
    deadline = time.monotonic() + 3 * CEILING_S
    while time.monotonic() < deadline and (not angles or angles[0] - angles[-1] < math.pi / 2):
        tg = np.asarray(js(page, "window.uvms.target"))
        assert np.linalg.norm(tg - c) == pytest.approx(r, abs=1e-3)
        a = math.atan2(tg[1] - c[1], tg[0] - c[0])
        if angles:  # unwrap
            a += 2 * math.pi * round((angles[-1] - a) / (2 * math.pi))
            assert a <= angles[-1] + 1e-6, "the target went backwards"
        angles.append(a)
        page.wait_for_timeout(200)
    assert angles[0] - angles[-1] >= math.pi / 2, f"the target swept {angles[0] - angles[-1]:.2f} rad only"
    # ... and the tool follows it, a quarter turn from where it started
    tl = np.asarray(js(page, "window.uvms.tool"))[1:]
    assert np.linalg.norm(tl - c) == pytest.approx(r, abs=0.01) and tl[1] < c[1] - 0.005, (tl, c)
    # the operator's view with the 3D view for the docs. Last of the tests that need the robot
    # armed: taking this picture holds the page's main thread (WebGL in software) so long on the
    # shared machine that the lease may lapse, which disarms the robot
    # (with the 3D view only for the docs' picture: software WebGL takes the shared CPU for minutes)
    docs = os.environ.get("UVMS_DOCS_SCREENSHOT") == "1"
    page.set_viewport_size({"width": 1600, "height": 1620})
    if docs:
        view_3d(page, True)
    assert js(page, "document.documentElement.scrollWidth") <= 1600  # no horizontal overflow
    p = shot(page, "console.png")
    view_3d(page, False)
    page.set_viewport_size({"width": 1600, "height": 1000})
    if docs:
        shutil.copy(p, ROOT / "docs" / "console.png")


def hold(page, selector: str, seconds: float) -> None:
    page.locator(selector).scroll_into_view_if_needed()
    box = page.locator(selector).bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    time.sleep(seconds)
    page.mouse.up()


def ops_result(page, needle: str, timeout_s: float = 15.0) -> str:
    """The ops result line once it (the pilot's sentence, or its detail on hover: the controller's
    own verdict) holds ``needle``: "<sentence> | <detail>"."""
    both = "(el => el.textContent + ' | ' + el.title)(document.querySelector('#ops-result'))"
    try:
        wait_js(page, f"{both}.includes({needle!r})", timeout_s)
    except AssertionError:
        raise AssertionError(f"ops result: {js(page, both)!r}") from None
    return js(page, both)


def press_until(page, selector: str, needle: str, timeout_s: float = CEILING_S / 3) -> str:
    """Press ``selector`` 2.5 s (the 1.5 s presses), again if a loaded page missed it (at most three
    times; a click never sends), until the ops result holds ``needle``; returns it."""
    for attempt in range(3):
        hold(page, selector, 2.5)
        try:
            return ops_result(page, needle, timeout_s)
        except AssertionError:
            if attempt == 2:
                raise
    raise AssertionError("unreachable")


def arms_by(system, user: str) -> list[dict]:
    return [a for a in system.audit() if a.get("what", "").split(" ")[0] in ("arm", "op") and "arm" in a.get("what", "")
            and "disarm" not in a.get("what", "") and a.get("who") == user]


def test_arming_needs_a_hold(system, page):
    """A click sends nothing; a 1.5 s hold sends the arm op, and the controller's verdict is shown
    (accepted, or refused with its reason: arming is the supervisor's decision, not the page's)."""
    ensure_control(page)
    page.click("#disarm")
    system.wait(lambda s: s["controller_state"] in ("disarmed", "estop"), CEILING_S)
    n_before = len(arms_by(system, "op"))
    page.click("#arm")  # a click is not a hold
    ops_result(page, "needs a 1.5 s press", CEILING_S)
    time.sleep(1.0)
    assert len(arms_by(system, "op")) == n_before and system.status()["controller_state"] != "armed"
    # the hold again if a loaded page missed it (as the e-stop test does): a click never arms
    text = press_until(page, "#arm", "arm by op")
    assert "accepted" in text or "refused (" in text, text
    assert len(arms_by(system, "op")) > n_before, "the hold did not reach the server"


def test_hold_pose_is_a_press_and_keeps_the_controller_armed_until_disarm(system, page):
    """HOLD POSE, pressed 1.5 s, puts the controller in its armed hold (controller.hold); the page
    shows the state; Disarm ends it."""
    ensure_control(page)
    if system.status()["controller_state"] == "estop":  # left latched by an earlier test
        page_op(page, "reset")
        system.wait(lambda s: s["controller_state"] != "estop", CEILING_S, "the e-stop reset")
    text = press_until(page, "#hold-pose", "hold by op")
    assert "accepted (holding the pose" in text, text
    assert text.startswith("Holding the pose: the vehicle and the arm keep where they are"), text  # pilot's words
    system.wait(lambda s: s["controller_state"] == "hold", CEILING_S, "the hold")
    wait_js(page, "document.querySelector('#st-state').textContent === 'hold'", CEILING_S, "the hold shown")
    page.click("#disarm")
    system.wait(lambda s: s["controller_state"] == "disarmed", CEILING_S, "the disarm")
    # the panel map knows the panel's edges: a point off it is refused with the edges named
    cy, cz = js(page, "window.uvms.desc.panel.center_yz_m")
    off = js(page, f"import('./js/panel.js').then(m => [m.offPanel({cy}, {cz}), m.offPanel({cy} + 10, {cz})])")
    assert off[0] is None and "is off the panel (y " in off[1] and "click inside its outline" in off[1], off
    assert not page.errors, page.errors


def test_estop_latches_until_reset_and_stops_the_thrusters(system, page):
    ensure_control(page)
    page.click("#estop")
    wait_js(page, "document.querySelector('#estop').textContent.includes('LATCHED')", CEILING_S, "latched")
    assert system.status()["controller_state"] == "estop"
    # the thrusters spin down (% of the rating): waited for on the page's own data, not the clock
    wait_js(page, "window.uvms.cols.thr.every(a => a.length && Math.abs(a[a.length - 1]) < 1.0)", CEILING_S,
            "the thrusters spun down")
    u = js(page, "window.uvms.cols.thr.map(a => a[a.length - 1])")
    assert max(abs(x) for x in u) < 1.0
    shot(page, "estop-latched.png")
    # still latched: arming is refused until reset (the hold again if a loaded page missed it)
    text = press_until(page, "#arm", "refused", 15.0)
    assert "reset" in text
    assert "LATCHED" in page.locator("#estop").inner_text()
    page.click("#reset")
    wait_js(page, "!document.querySelector('#estop').textContent.includes('LATCHED')", CEILING_S, "unlatched")
    assert system.status()["controller_state"] == "disarmed"
    assert not page.errors, page.errors


# ------------------------------------------------------------------------------------------------
# roles and the pilot lease


def test_a_viewer_finds_every_command_control_disabled_while_plots_update(system, browser, page):
    ensure_control(page)
    if system.status()["controller_state"] == "estop":  # left latched by an earlier test
        page_op(page, "reset")
        system.wait(lambda s: s["controller_state"] != "estop", CEILING_S, "the e-stop reset")
    pg = open_page(browser, system, "viewer")
    PAGES["viewer"] = pg
    assert pg.locator("#me-role").inner_text() == "viewer"
    wait_js(pg, "document.querySelectorAll('#params tbody tr').length >= 20", CEILING_S, "the parameter rows")
    # every control of the page is a command control (data-cmd) or one only for looking (data-view):
    # a new control without either fails here
    unmarked = js(pg, "[...document.querySelectorAll('button, input, select, textarea')]"
                      ".filter(e => !e.hasAttribute('data-cmd') && !e.hasAttribute('data-view'))"
                      ".map(e => e.outerHTML.slice(0, 100))")
    assert not unmarked, unmarked
    controls = js(pg, "[...document.querySelectorAll('[data-cmd]')].map(e => ({what: e.dataset.cmd + ' ' +"
                      " (e.id || e.dataset.key || e.dataset.cam || e.dataset.apply || e.tagName), disabled: e.disabled,"
                      " title: e.title}))")
    assert len(controls) > 60, len(controls)  # the page's, the parameters', the admin panel's
    enabled = [c["what"] for c in controls if not c["disabled"]]
    assert not enabled, f"enabled for a viewer: {enabled}"
    unexplained = [c["what"] for c in controls if "viewer" not in c["title"]]
    assert not unexplained, f"no tooltip saying why: {unexplained}"
    assert pg.locator("#admin").is_hidden()
    # nothing is sent whatever the viewer does: e-stop, a hold on arm, arrow keys, clicks on the map
    sent = []
    pg.on("request", lambda r: sent.append(f"{r.method} {r.url}") if r.method not in ("GET", "HEAD") else None)
    for sel in ("#estop", "#take-control", "#traj-send"):
        b = pg.locator(sel).bounding_box()
        pg.mouse.click(b["x"] + b["width"] / 2, b["y"] + b["height"] / 2)
    hold(pg, "#arm", 2.0)
    pg.click(".brand")
    for key in ("ArrowRight", "ArrowDown"):
        pg.keyboard.press(key)
    b = pg.locator("#panelmap").bounding_box()
    pg.mouse.click(b["x"] + b["width"] / 3, b["y"] + b["height"] / 3)
    assert js(pg, "window.uvms.waypoints.length") == 0
    assert js(pg, "window.uvms.jogs || 0") == 0
    # ... while the plots update and the pilot is shown
    n0 = int(pg.locator("#plot-force").get_attribute("data-n") or 0)
    wait_js(pg, f"+document.querySelector('#plot-force').dataset.n > {n0 + 20}", CEILING_S, "the viewer's force plot grows")
    wait_js(pg, "document.querySelector('#st-pilot').textContent === 'op'", CEILING_S, "op shown in control")
    assert not sent, sent
    assert system.status()["controller_state"] != "estop"
    shot(pg, "viewer.png")
    assert not pg.errors, pg.errors


def test_the_admin_panel_shows_the_audit_log_and_manages_users(system, browser, page):
    # every wait is for the page's own event, bounded by a ceiling that only ends a hang (a page
    # on a machine busy with other work answers in seconds, not milliseconds)
    assert system.client().login("op2", "not-op2s-password").status_code == 401  # a refusal to see
    adm = open_page(browser, system, "admin", height=1700)
    try:
        adm.locator("#admin").wait_for(state="visible", timeout=CEILING_MS)
        # the audit log, newest first, outcome coloured: the refused login is there, in red
        wait_js(adm, "document.querySelectorAll('#audit tbody tr').length > 3", CEILING_S, "audit rows")
        ids = js(adm, "[...document.querySelectorAll('#audit tbody tr')].map(r => +r.dataset.id)")
        assert ids == sorted(ids, reverse=True)
        refused = adm.locator("#audit tbody tr.bad")
        assert refused.count() >= 1
        assert "refused" in refused.first.locator(".outcome").inner_text()
        assert adm.locator("#audit tbody tr.ok").count() >= 1
        # add a user: the one-time password is shown once
        wait_js(adm, "document.querySelectorAll('#users tbody tr').length >= 4", CEILING_S, "the users")
        adm.fill("#user-name", "newop")
        adm.select_option("#user-role", "operator")
        adm.click("#user-add")
        adm.locator("#new-password").wait_for(state="visible", timeout=CEILING_MS)
        one_time = adm.locator("#new-password").inner_text().strip()
        assert len(one_time) >= 10
        wait_js(adm, "!!document.querySelector('#users tr[data-user=newop]')", CEILING_S, "newop listed")
        shot(adm, "admin.png", full_page=True)
        # newop logs in with it and must choose a new password first
        ctx = browser.new_context()
        try:
            pg = ctx.new_page()
            pg.goto(system.url + "/login.html")
            pg.fill("#login-user", "newop")
            pg.fill("#login-pass", one_time)
            pg.click("#login-submit")
            pg.locator("#change-form").wait_for(state="visible", timeout=CEILING_MS)
            pg.fill("#change-new", "newop-own-pass-1")
            pg.fill("#change-new2", "newop-own-pass-2")
            pg.click("#change-submit")
            wait_js(pg, "document.querySelector('#change-result').textContent.includes('differ')", CEILING_S,
                    "the passwords differ")
            pg.fill("#change-new2", "newop-own-pass-1")
            pg.click("#change-submit")
            pg.wait_for_url(lambda u: u.rstrip("/") == system.url, timeout=CEILING_MS, wait_until="commit")
            wait_js(pg, "window.uvms && window.uvms.me.role === 'operator'", CEILING_S, "newop on the console")
        finally:
            ctx.close()
        assert system.client().login("newop", "newop-own-pass-1").status_code == 200
        # change the role, then remove the user
        adm.select_option("#users tr[data-user=newop] select", "viewer")
        wait_js(adm, "document.querySelector('#users-result').textContent.includes('newop is now viewer')", CEILING_S)
        assert {u.get("name", u.get("user")): u["role"] for u in system.admin().get("/api/users").json()["users"]
                }["newop"] == "viewer"
        adm.once("dialog", lambda d: d.accept())
        adm.click("#users tr[data-user=newop] button[data-remove]")
        wait_js(adm, "!document.querySelector('#users tr[data-user=newop]')", CEILING_S, "newop removed")
        assert system.client().login("newop", "newop-own-pass-1").status_code == 401
        # a forced takeover: op is not asked, both pages show the admin in control
        ensure_control(page)
        wait_js(adm, "!document.querySelector('#force-control').disabled", CEILING_S, "force enabled")
        adm.click("#force-control")
        wait_js(adm, "document.querySelector('#st-pilot').textContent === 'admin (you)'", CEILING_S, "admin in control")
        wait_js(page, "document.querySelector('#st-pilot').textContent === 'admin'", CEILING_S, "op's page shows admin")
        wait_js(page, "document.querySelector('#arm').disabled", CEILING_S, "op's arm disabled")
        assert page.locator("#takeover").is_hidden()
        assert [a for a in system.audit() if a["what"] == "lease force" and a["who"] == "admin"]
        adm.click("#release-control")
        wait_js(page, "document.querySelector('#st-pilot').textContent === 'nobody'", CEILING_S, "released")
        take_control(page)
        # log out: back to the login page, the session gone
        adm.click("#logout")
        adm.wait_for_url("**/login.html", timeout=CEILING_MS)
        assert adm.evaluate("() => fetch('/api/session').then(r => r.status)") == 401
        assert not adm.errors, adm.errors
    finally:
        adm.context.close()


def test_a_takeover_request_asks_the_holder_who_gives_control(system, browser, page):
    ensure_control(page)
    op2 = open_page(browser, system, "op2")
    PAGES["op2"] = op2
    wait_js(op2, "document.querySelector('#st-pilot').textContent === 'op'", CEILING_S, "op shown in control on op2's page")
    # an operator without control: e-stop, preview, camera, the simulator's live faults (no lease:
    # docs/faults.md "Live faults") and Take control only
    enabled = set(js(op2, "[...document.querySelectorAll('[data-cmd]')].filter(e => !e.disabled).map(e => e.dataset.cmd)"))
    # (and an alarm's Acknowledge / Shelve, when one is listed: any operator may, server/routes/ops.py)
    assert enabled - {"alarm"} == {"estop", "preview", "camera", "fault", "take"}, enabled
    assert "op is in control" in op2.locator("#arm").get_attribute("title")
    op2.click("#take-control")
    wait_js(op2, "document.querySelector('#control-result').textContent.includes('waiting for the answer (it lapses after 60 s)')",
            10, "op2 told it asked, and for how long")
    page.locator("#takeover").wait_for(state="visible", timeout=10_000)
    assert "op2 asks for control" in page.locator("#takeover").inner_text()
    assert not js(op2, "window.uvms.holding")
    shot(page, "takeover-request.png")
    page.click("#takeover-give")
    for pg, shown in ((page, "op2"), (op2, "op2 (you)")):
        wait_js(pg, f"document.querySelector('#st-pilot').textContent === {shown!r}", 10, f"op2 in control ({shown})")
    assert js(op2, "window.uvms.holding") and not js(page, "window.uvms.holding")
    assert page.locator("#arm").is_disabled() and page.locator("#take-control").is_enabled()
    assert op2.locator("#arm").is_enabled() and op2.locator("#release-control").is_enabled()
    # the other answer: op asks back, and op2 keeps control
    page.click("#take-control")
    op2.locator("#takeover").wait_for(state="visible", timeout=10_000)
    assert "op asks for control" in op2.locator("#takeover").inner_text()
    op2.click("#takeover-keep")
    wait_js(op2, "document.querySelector('#control-result').textContent.includes('You kept control')", CEILING_S, "op2 kept it")
    op2.locator("#takeover").wait_for(state="hidden", timeout=10_000)
    for pg in (page, op2):
        wait_js(pg, "window.uvms.leaseRequest === null || window.uvms.leaseRequest === undefined", CEILING_S, "no request left")
    assert js(op2, "window.uvms.holding") and not js(page, "window.uvms.holding")
    assert js(page, "document.querySelector('#st-pilot').textContent") == "op2"
    viewer = PAGES.get("viewer")
    if viewer is not None:
        wait_js(viewer, "document.querySelector('#st-pilot').textContent === 'op2'", CEILING_S, "the viewer shows op2")


def test_a_pilot_that_closes_its_page_loses_control_and_the_robot_disarms(system, browser, page):
    op2 = PAGES.get("op2")
    if op2 is None:  # run on its own: op2 takes control from op
        ensure_control(page)
        op2 = open_page(browser, system, "op2")
        op2.click("#take-control")
        page.locator("#takeover").wait_for(state="visible", timeout=10_000)
        page.click("#takeover-give")
        wait_js(op2, "window.uvms.holding", CEILING_S, "op2 in control")
    # op2 arms from its page (an arm under a lease: the controller binds it to the pilot stream)
    # (without contact an arm approaches the panel first: armed too, bound to the pilot as well)
    watchers = [page] + ([PAGES["viewer"]] if "viewer" in PAGES else [])
    shown = "document.querySelector('#st-armed').textContent === 'yes'"
    deadline = time.monotonic() + 60 + RESTART_AFTER_S
    restart_at = time.monotonic() + RESTART_AFTER_S
    while True:
        if time.monotonic() > restart_at:  # left breached and drifted by an earlier test: a fresh run
            system.restart_robot()
            restart_at = deadline
        page_op(op2, "reset")
        hold(op2, "#arm", 2.0)
        ops_result(op2, "arm by op2")
        try:
            for pg in watchers:
                wait_js(pg, shown, 5, "armed shown")
            if system.status()["controller_state"] in ("armed", "approach"):
                break
        except AssertionError:
            pass
        assert time.monotonic() < deadline, f"op2 could not arm: {system.status()}"
    op2.context.close()  # the pilot's browser goes away: no more heartbeats
    PAGES.pop("op2", None)
    for pg in watchers:
        wait_js(pg, "document.querySelector('#st-pilot').textContent === 'nobody'", 3 * LEASE_S + 10,
                "nobody in control after the lease")
        wait_js(pg, "document.querySelector('#st-armed').textContent === 'no'", CEILING_S, "disarmed shown")
        assert "Nobody is in control" in pg.locator("#control-who").inner_text()
    st = system.status()
    assert st["pilot"] is None and not st["armed"] and st["controller_state"] != "armed"
    assert page.locator("#take-control").is_enabled() and page.locator("#arm").is_disabled()
    shot(page, "lease-expired.png")
    assert not page.errors, page.errors


def test_too_many_failed_logins_lock_the_login_with_a_countdown(system, browser):
    """Last in the module: the failures lock logins from this address for a while."""
    ctx = browser.new_context(viewport={"width": 1000, "height": 800})
    try:
        pg = ctx.new_page()
        pg.set_default_timeout(CEILING_MS)  # a loaded console checks each password for seconds
        pg.goto(system.url + "/login.html")
        pg.fill("#login-user", "op2")
        for _ in range(8):  # 5 failures for a name or an address within 5 minutes lock it
            pg.fill("#login-pass", "not-the-password")
            pg.click("#login-submit")
            wait_js(pg, "document.querySelector('#login-result').classList.contains('bad')", CEILING_S, "an answer")
            if "Too many" in pg.locator("#login-result").inner_text():
                break
            pg.evaluate("() => { document.querySelector('#login-result').className = 'result'; }")
        text = pg.locator("#login-result").inner_text()
        assert "Too many failed attempts: try again in" in text and text.rstrip().endswith("s."), text
        assert pg.locator("#login-submit").is_disabled()
        shot(pg, "login-throttled.png")
        # the countdown ends, the button comes back, and the right password works again
        wait_js(pg, "!document.querySelector('#login-submit').disabled", 330, "the lock's end")
        assert "try again now" in pg.locator("#login-result").inner_text()
        pg.fill("#login-pass", system.users["op2"][1])
        deadline = time.monotonic() + 60
        while True:  # (the server's lock may end a moment after the page's countdown)
            pg.click("#login-submit")
            try:  # the console's address is enough: its page is checked below, and a retry would find no form
                pg.wait_for_url(lambda u: u.rstrip("/") == system.url, timeout=5_000, wait_until="commit")
                break
            except Exception:
                assert time.monotonic() < deadline, pg.locator("#login-result").inner_text()
                wait_js(pg, "!document.querySelector('#login-submit').disabled", 330, "the lock's end")
                pg.fill("#login-pass", system.users["op2"][1])
        wait_js(pg, "window.uvms && window.uvms.me.user === 'op2'", CEILING_S, "op2 on the console")
    finally:
        ctx.close()
