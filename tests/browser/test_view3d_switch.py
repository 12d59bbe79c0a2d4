"""The page's 3D switch (web/js/scene.js) in real chromium with software WebGL (SwiftShader).

Without a remembered choice the view starts off where the browser has no graphics card (viser's
frames would hold the page's main thread, its heartbeat and its e-stop) and says why; the switch
turns it on (viser's canvas, nothing of viser's own panels over it, frames paced) and off again
(the frame emptied: no canvas, nothing fetched from /viser/), and the choice, off or on, survives
a reload (localStorage). The clicks are real clicks on the switch, the one taken while the view
renders included: the page must stay clickable then. Every wait is on the page's state or on an
event, with ceilings that only end a hang on a loaded machine."""

from __future__ import annotations

import time

import pytest
from test_console_browser import ARGS, BROWSER_MAX_SPEED, CEILING_S, CHROMIUM, js, login, wait_js  # noqa: F401  (skips without chromium)

from console_helpers import started_system  # noqa: E402  (tests/server, put on sys.path by the import above)

FRAME = "document.querySelector('#view3d')"
#: the frame's document has viser's canvas
CANVAS = f"!!({FRAME}.contentDocument && {FRAME}.contentDocument.querySelector('canvas'))"
#: the top element at a 5 x 5 grid over the frame (corners 8 px in, where viser puts its control
#: panel, notices and connection bar) is viser's canvas everywhere: nothing of viser's covers it
NOTHING_OVER_CANVAS = f"""(() => {{
  const d = {FRAME}.contentDocument, w = d.documentElement.clientWidth, h = d.documentElement.clientHeight;
  const tops = [];
  for (const fx of [0, .25, .5, .75, 1]) for (const fy of [0, .25, .5, .75, 1]) {{
    const e = d.elementFromPoint(8 + fx * (w - 16), 8 + fy * (h - 16));
    tops.push(!e ? null : e.tagName === 'CANVAS' ? 'CANVAS'
      : e.tagName + '.' + e.className + ' "' + (e.textContent || '').slice(0, 40) + '" in '
        + (e.parentElement && e.parentElement.className));
  }}
  return tops;
}})()"""


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    with started_system(tmp_path_factory.mktemp("view3d"), scenario="tank", viser=True, record=False,
                        max_speed=BROWSER_MAX_SPEED) as s:
        yield s


def console_up(pg) -> None:
    """The page's console has run (its 3D view applied: scene.show comes before the telemetry
    socket) and a telemetry frame is in."""
    wait_js(pg, "window.uvms && window.uvms.cols !== null && window.uvms.frames > 0", CEILING_S, "the console with its frames")


def test_the_3d_switch_turns_the_view_off_and_on_and_is_remembered(system):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            ctx = b.new_context(viewport={"width": 1366, "height": 768})
            viser_requests = []
            ctx.on("request", lambda r: viser_requests.append(r.url) if "/viser/" in r.url else None)
            pg = ctx.new_page()
            pg.set_default_timeout(120_000)  # a ceiling: a loaded machine delays actions, never ends them
            errors = []
            pg.on("pageerror", lambda e: errors.append(str(e)))
            login(pg, system, "op")
            console_up(pg)

            # no choice yet, software WebGL: off, saying why; nothing fetched from viser
            gl = js(pg, "window.uvms.gl")
            assert gl["software"] is True, gl  # the browser tests run chromium on SwiftShader (ARGS)
            assert js(pg, "document.querySelector('#view3d-switch').checked") is False
            assert js(pg, f"{FRAME}.src") == "about:blank"
            assert js(pg, f"{FRAME}.getBoundingClientRect().height") > 200  # empty, in its place
            note = pg.locator("#view3d-off")
            assert note.is_visible() and "without a graphics card" in note.inner_text(), note.inner_text()
            assert "SwiftShader" in note.inner_text()
            assert viser_requests == []
            assert js(pg, "localStorage.getItem('uvms.view3d')") is None

            # on: viser's canvas, none of viser's own panels over it, its frames drawn (paced)
            pg.click("#view3d-switch")
            assert js(pg, "localStorage.getItem('uvms.view3d')") == "on"
            wait_js(pg, f"{FRAME}.src.includes('/viser/')", CEILING_S, "3D on")
            assert viser_requests, "the frame fetched nothing from /viser/"
            wait_js(pg, CANVAS, 180, "viser's canvas in the frame")
            wait_js(pg, f"!!{FRAME}.contentDocument.getElementById('uvms-hide-viser')", CEILING_S, "viser's panels hidden")
            wait_js(pg, f"{FRAME}.contentWindow.__uvmsPaced === true && window.uvms.frames3d >= 2", 180,
                    "the 3D view drawing its (paced) frames")
            # viser shows an "Inactive" bar with its buttons until its websocket is up: wait for its
            # scene to be connected (a ceiling on a hang), then nothing may cover the canvas
            deadline = time.monotonic() + 120
            while (tops := js(pg, NOTHING_OVER_CANVAS)) != ["CANVAS"] * 25 and time.monotonic() < deadline:
                time.sleep(1.0)
            assert tops == ["CANVAS"] * 25, tops
            assert not note.is_visible()
            paced = pg.locator("#view3d-paced").inner_text()
            assert "No graphics card (SwiftShader)" in paced and "at most 5 times a second" in paced, paced

            # off while it renders: a real click on the switch, then the frame is emptied
            pg.click("#view3d-switch")
            wait_js(pg, f"{FRAME}.src === 'about:blank'", CEILING_S, "3D off")
            wait_js(pg, f"!({CANVAS})", CEILING_S, "no canvas left in the frame")
            assert js(pg, "localStorage.getItem('uvms.view3d')") == "off"
            assert note.is_visible() and note.inner_text().startswith("The 3D view is off. Tick"), note.inner_text()
            assert not pg.locator("#view3d-paced").is_visible()

            # remembered off: a reload keeps it off and fetches nothing from viser
            viser_requests.clear()
            pg.reload()
            console_up(pg)
            assert js(pg, "document.querySelector('#view3d-switch').checked") is False
            assert js(pg, f"{FRAME}.src") == "about:blank"
            assert viser_requests == []

            # remembered on: ticked again, a reload brings the view back (the choice beats the default)
            pg.click("#view3d-switch")
            wait_js(pg, f"{FRAME}.src.includes('/viser/')", CEILING_S, "3D on again")
            pg.reload()
            console_up(pg)
            assert js(pg, "document.querySelector('#view3d-switch').checked") is True
            wait_js(pg, f"{FRAME}.src.includes('/viser/')", CEILING_S, "3D on after the reload")
            wait_js(pg, CANVAS, 180, "viser's canvas after the reload")
            assert js(pg, "localStorage.getItem('uvms.view3d')") == "on"
            assert errors == []
        finally:
            b.close()
