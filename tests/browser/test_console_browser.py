"""The console in a real browser: Playwright driving Debian's chromium headless (software WebGL
through SwiftShader), against a real uvicorn console and real controller and plant processes on
a private loopback bus. Screenshots go to test-artifacts/ (set UVMS_DOCS_SCREENSHOT=1 to also
refresh docs/console.png).

Needs ``/usr/bin/chromium`` (Debian's ``chromium`` package; Playwright's own browser downloads are
not used); skipped with that reason without it.
"""

from __future__ import annotations

import io
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "server"))

from console_helpers import ROOT, ConsoleSystem, pid_alive  # noqa: E402

CHROMIUM = os.environ.get("UVMS_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-background-networking", "--disable-component-update", "--no-first-run", "--disable-sync"]
ARTIFACTS = ROOT / "test-artifacts"

# Outside CI a machine without chromium skips these; in CI (CI=true) a missing browser must fail.
pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists() and not os.environ.get("CI"),
                                reason=f"no chromium at {CHROMIUM} (apt-get install -y chromium)")


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    s = ConsoleSystem(tmp_path_factory.mktemp("browser"), scenario="tank", viser=True, record=True)
    s.start()
    try:
        yield s
    finally:
        pids = s.pids()
        s.stop()
        time.sleep(0.2)
        assert not [p for p in pids if pid_alive(p)], "a process survived the system"


@pytest.fixture(scope="module")
def page(system, tmp_path_factory):
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM, args=ARGS,
            headless=True, viewport={"width": 1600, "height": 1000})
        try:
            pg = ctx.new_page()
            pg.set_default_timeout(30_000)
            pg.errors = []
            pg.on("pageerror", lambda e: pg.errors.append(str(e)))
            pg.goto(system.url + "/")
            yield pg
        finally:
            ctx.close()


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


def settle(system, page, timeout_s: float = 40.0) -> None:
    """Armed and tracking with small position errors (a latched breach is reset and re-armed)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        system.armed_and_tracking()
        ok = js(page, """(() => { const c = window.uvms.cols; const n = c && c.t.length;
            if (!n || !window.uvms.status || window.uvms.status.controller_state !== 'armed') return false;
            const k = n - 1; const f = (i) => Math.abs(c.e[i][k]) / Math.max(c.hi[i][k], -c.lo[i][k]);
            return f(1) < 0.3 && f(2) < 0.3; })()""")
        if ok:
            return
        time.sleep(0.5)
    raise AssertionError("the controller did not settle")


def test_the_console_loads_with_every_link_up(system, page):
    assert "uvms console" in page.title()
    wait_js(page, "document.querySelector('#link-browser').classList.contains('up')", what="browser-server up")
    for chip in ("#link-bus", "#link-controller", "#link-plant"):
        wait_js(page, f"document.querySelector('{chip}').classList.contains('up')", what=chip)
    wait_js(page, "document.querySelector('#st-state').textContent !== '?'")
    assert page.locator("#estop").is_visible()
    assert page.locator("#params tbody tr").count() >= 20  # every live parameter, with its unit
    assert page.locator("tr[data-key='performance.position.rho_inf'] td").nth(2).inner_text() == "m"
    assert not page.errors, page.errors


def test_the_3d_canvas_renders(system, page):
    from PIL import Image

    frame = page.frame_locator("#view3d")
    canvas = frame.locator("canvas").first
    canvas.wait_for(state="visible", timeout=60_000)
    wait_js(page, "!!document.querySelector('#view3d').contentDocument.querySelector('canvas')")
    time.sleep(3.0)  # a few frames of the scene
    try:  # viser's notice about software WebGL: dismiss it for the picture
        frame.locator("[class*=Notification] [class*=CloseButton]").first.click(timeout=3000)
    except Exception:
        pass
    png = page.locator("#view3d").screenshot(timeout=90_000)
    (ARTIFACTS / "view3d.png").write_bytes(png)
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    # not a blank canvas: many distinct colours (hull, panel, arm, grid, background)
    colours = len(np.unique(img.reshape(-1, 3).astype(np.uint8), axis=0))
    assert img.std() > 10 and colours > 50, (img.std(), colours)
    size = js(page, "(() => { const cs = [...document.querySelector('#view3d').contentDocument.querySelectorAll('canvas')];"
                    " const c = cs.sort((a, b) => b.width * b.height - a.width * a.height)[0];"
                    " return [c.width, c.height]; })()")
    assert size[0] > 200 and size[1] > 200


def test_the_force_plot_updates(system, page):
    n0 = int(page.locator("#plot-force").get_attribute("data-n") or 0)
    s0 = js(page, "window.uvms.samples")
    wait_js(page, f"+document.querySelector('#plot-force').dataset.n > {n0 + 20}", 40, "the force plot's data grows")
    wait_js(page, f"window.uvms.samples > {s0 + 20}", 40, "samples keep arriving")
    pts = int(page.locator("#plot-force").get_attribute("data-points"))
    assert 0 < pts <= 2400  # a bounded window
    t = js(page, "window.uvms.cols.t.slice(-50)")
    assert all(b > a for a, b in zip(t, t[1:]))  # source time, in order


def test_a_new_trajectory_moves_the_target_then_the_tool(system, page):
    settle(system, page)
    # hold the target where the tool is (the scenario's sine keeps it moving), then settle there
    r = system.post("/api/reference", {"path": {"type": "waypoints", "points_m": [
        [round(js(page, "window.uvms.tool[1]"), 4), round(js(page, "window.uvms.tool[2]"), 4)]],
        "speed_mps": 0.02}, "from_tool": True, "by": "test"})
    assert r.status_code == 200 and r.json()["accepted"], r.text
    time.sleep(2.0)
    settle(system, page)
    tool = js(page, "window.uvms.tool")
    start = [round(tool[1], 4), round(tool[2], 4)]
    goal = [round(start[0] + 0.03, 4), start[1]]
    page.select_option("#traj-type", "waypoints")
    page.fill("#wp-speed", "0.03")
    page.fill("#wp-points", f"{goal[0]}, {goal[1]}")  # from the tool, wherever it is when sent
    page.click("#traj-preview")
    wait_js(page, "document.querySelector('#traj-result').textContent.includes('feasible')", 10, "preview")
    assert "ok" in page.locator("#traj-result").get_attribute("class")
    prev = js(page, "window.uvms.previewPts")
    assert prev[0] == pytest.approx(start, abs=0.005) and prev[-1] == pytest.approx(goal, abs=1e-6)
    page.click("#traj-send")
    try:
        wait_js(page, "document.querySelector('#traj-result').textContent.includes('new reference')", 10)
    except AssertionError:
        raise AssertionError(f"not accepted: {page.locator('#traj-result').inner_text()}") from None
    # the target moves first (1 s of minimum-jerk motion), then the tool follows
    wait_js(page, f"Math.abs(window.uvms.target[0] - ({goal[0]})) < 1e-3", 20, "target at the goal")
    wait_js(page, f"window.uvms.tool[1] - ({tool[1]}) > 0.015", 20, "tool following")
    # the whole page in the viewport (plots off screen are not redrawn), for the picture
    page.set_viewport_size({"width": 1600, "height": 1620})
    try:
        page.frame_locator("#view3d").locator("[class*=Notification] [class*=CloseButton]").first.click(timeout=2000)
    except Exception:
        pass
    time.sleep(1.5)
    assert js(page, "document.documentElement.scrollWidth") <= 1600  # no horizontal overflow
    p = shot(page, "console.png")
    page.set_viewport_size({"width": 1600, "height": 1000})
    if os.environ.get("UVMS_DOCS_SCREENSHOT") == "1":
        shutil.copy(p, ROOT / "docs" / "console.png")


def test_an_infeasible_parameter_is_refused_with_its_reason_and_nothing_changes(system, page):
    # the 3D view has been checked and pictured: spare the shared CPU its software WebGL from here
    page.evaluate("() => { document.querySelector('#view3d').src = 'about:blank'; }")
    settle(system, page)
    before = system.get("/api/params").json()["params"]
    key = "performance.position.rho_inf"
    box = page.locator(f"input[data-key='{key}']")
    box.fill("1e-7")
    page.click(f"button[data-apply='{key}']")
    wait_js(page, "document.querySelector('#params-result').textContent.includes('refused')", 10, "refusal")
    text = page.locator("#params-result").inner_text()
    assert "nothing changed" in text and ("envelope y" in text or "envelope z" in text), text
    assert "bad" in page.locator("#params-result").get_attribute("class")
    assert box.input_value() == str(before[key]).rstrip("0").rstrip(".") or float(box.input_value()) == before[key]
    assert system.get("/api/params").json()["params"] == before
    page.locator("#params-result").scroll_into_view_if_needed()
    shot(page, "parameter-refused.png")


def hold(page, selector: str, seconds: float) -> None:
    page.locator(selector).scroll_into_view_if_needed()
    box = page.locator(selector).bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    time.sleep(seconds)
    page.mouse.up()


def ops_result(page, needle: str, timeout_s: float = 15.0) -> str:
    try:
        wait_js(page, f"document.querySelector('#ops-result').textContent.includes({needle!r})", timeout_s)
    except AssertionError:
        raise AssertionError(f"ops result: {page.locator('#ops-result').inner_text()!r}") from None
    return page.locator("#ops-result").inner_text()


def test_arming_needs_a_hold(system, page):
    """A click sends nothing; a 1.5 s hold sends the arm op, and the controller's verdict is shown
    (accepted, or refused with its reason: arming is the supervisor's decision, not the page's)."""
    page.click("#disarm")
    system.wait(lambda s: s["controller_state"] in ("disarmed", "estop"), 10.0)
    n_before = len([e for e in system.get("/api/events?limit=500").json() if "arm by browser" in e["text"]
                    and not e["text"].startswith("disarm")])
    page.click("#arm")  # a click is not a hold
    ops_result(page, "1.5 s hold")
    time.sleep(1.0)
    arms = [e for e in system.get("/api/events?limit=500").json() if "arm by browser" in e["text"]
            and not e["text"].startswith("disarm")]
    assert len(arms) == n_before and system.status()["controller_state"] != "armed"
    hold(page, "#arm", 2.5)
    text = ops_result(page, "arm by browser:")
    assert "accepted" in text or "refused (" in text, text
    arms = [e for e in system.get("/api/events?limit=500").json() if e["kind"] == "audit"
            and e["text"].startswith("arm by browser:")]
    assert arms, "the hold did not reach the controller"


def test_estop_latches_until_reset_and_stops_the_thrusters(system, page):
    page.click("#estop")
    wait_js(page, "document.querySelector('#estop').textContent.includes('LATCHED')", 10, "latched")
    assert system.status()["controller_state"] == "estop"
    time.sleep(1.5)
    u = js(page, "window.uvms.cols.thr.map(a => a[a.length - 1])")
    assert max(abs(x) for x in u) < 1.0  # % of the rating: the thrusters spun down
    shot(page, "estop-latched.png")
    # still latched: arming is refused until reset
    hold(page, "#arm", 2.5)
    assert "reset" in ops_result(page, "refused")
    assert "LATCHED" in page.locator("#estop").inner_text()
    page.click("#reset")
    wait_js(page, "!document.querySelector('#estop').textContent.includes('LATCHED')", 10, "unlatched")
    assert system.status()["controller_state"] == "disarmed"
    assert not page.errors, page.errors
