"""Review in the browser (issue 14 item 8, docs/console.md "Recordings"): a finished live run's
recording opens from the page's recordings list in the Rerun web viewer that the console serves
itself (``/review/``, server/review.py), in real chromium with software WebGL, with no network
and nothing installed.

- ``/review/`` needs a login, like ``/api/*`` (401 without one);
- the list's "review" link of a finished run opens a new tab on ``/review/?url=...``; the viewer's
  page, script and wasm come from the console, and the viewer fetches the recording's bytes by the
  signed link the list gave (its fetch carries no cookie; 200, the file's whole size); a forged or
  altered link is refused (403);
- the viewer runs (its canvas, no crash message) and nothing is fetched from another origin.
"""

from __future__ import annotations

import os
import time

import pytest
from test_console_browser import ARGS, ARTIFACTS, BROWSER_MAX_SPEED, CEILING_S, CHROMIUM, js, login, wait_js  # noqa: F401

from console_helpers import started_system  # noqa: E402  (tests/server, put on sys.path by the import above)


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    with started_system(tmp_path_factory.mktemp("review"), scenario="tank", viser=False, record=True,
                        max_speed=BROWSER_MAX_SPEED) as s:
        yield s


def finished_recording(system) -> dict:
    """A live run recorded for a few seconds of plant time, then ended (the robot restarted: a
    new run begins), so that its file is closed."""
    viewer = system.login("viewer")
    system.wait(lambda s: s["t_s"] >= 3.0, CEILING_S, "3 s of plant time recorded")
    system.restart_robot()
    deadline = time.monotonic() + CEILING_S
    while time.monotonic() < deadline:
        done = [r for r in viewer.get("/api/recordings").json()["recordings"] if not r["active"]]
        if done:
            return done[0]
        time.sleep(0.5)
    raise AssertionError("no finished recording listed")


def test_a_recording_opens_in_the_viewer_served_by_the_console(system):
    from playwright.sync_api import sync_playwright

    assert system.client().get("/review/").status_code == 401  # a login first, like the API
    rec = finished_recording(system)
    # the viewer's fetch carries no cookie: the list gives a signed link, and a forged one is refused
    assert rec["review"].startswith("/review/rrd/") and rec["review"].endswith("/" + rec["name"])
    anon = system.client()
    assert anon.get(rec["review"]).status_code == 200
    exp, sig = rec["review"].split("/")[3:5]
    for forged in (f"/review/rrd/{int(exp) + 1}/{sig}/{rec['name']}", f"/review/rrd/{exp}/{sig[:-2]}AA/{rec['name']}"):
        r = anon.get(forged)
        assert r.status_code == 403 and "recordings list" in r.json()["detail"], forged
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            ctx = b.new_context(viewport={"width": 1600, "height": 1000})
            foreign, rrd = [], []
            ctx.on("request", lambda r: foreign.append(r.url)
                   if not r.url.startswith(system.url) and not r.url.startswith(("data:", "blob:")) else None)
            ctx.on("response", lambda r: rrd.append(r) if "/review/rrd/" in r.url else None)
            pg = ctx.new_page()
            pg.set_default_timeout(CEILING_S * 1000)
            login(pg, system, "viewer")
            link = pg.locator(f"#recordings li:has-text('{rec['name']}') a.review")
            wait_js(pg, f"[...document.querySelectorAll('#recordings a.review')].some(a => "
                        f"a.href.includes('{rec['name']}'))", CEILING_S, "the finished run's review link")
            with ctx.expect_page() as new:
                link.first.click()
            view = new.value
            logs: list[str] = []
            view.on("console", lambda m: logs.append(f"{m.type}: {m.text}"))
            view.set_default_timeout(CEILING_S * 1000)
            assert "/review/?url=" in view.url, view.url
            # the 43 MB wasm compiles on a software machine: a ceiling, not a timing
            wait_js(view, "!!document.querySelector('canvas')", 3 * CEILING_S, "the viewer's canvas")
            deadline = time.monotonic() + 3 * CEILING_S
            while not any(r.status == 200 for r in rrd) and time.monotonic() < deadline:
                view.wait_for_timeout(500)  # (Playwright's sync API hands its events over only inside its calls)
            ok = [r for r in rrd if r.status == 200]
            assert ok, ([(r.url, r.status) for r in rrd], logs[-20:])
            # the whole recording, through the session: its length said and the transfer finished
            # without a network error (not its body: chromium need not keep a multi-MB body
            # for the inspector, "No data found for resource")
            assert int(ok[0].headers["content-length"]) == rec["size_bytes"], ok[0].headers
            assert ok[0].finished() is None
            view.wait_for_timeout(5000)  # let it decode and draw (what is asserted next must hold after that too)
            assert "Rerun has crashed" not in js(view, "document.body.innerText"), logs[-20:]
            assert js(view, "!!document.querySelector('canvas')"), logs[-20:]
            assert foreign == [], foreign  # offline: nothing from another origin
            path = ARTIFACTS / "review.png"
            view.screenshot(path=str(path), timeout=90_000)
            if os.environ.get("UVMS_DOCS_SCREENSHOT"):
                # for the docs, the recording drawn: wait until its green lines (f_d, the desired
                # path) are on screen; software WebGL draws the first frame late
                import shutil
                from pathlib import Path

                deadline = time.monotonic() + 10 * CEILING_S
                while _green_pixels(path) < 200 and time.monotonic() < deadline:
                    view.wait_for_timeout(5000)
                    view.screenshot(path=str(path), timeout=90_000)
                assert _green_pixels(path) >= 200, "the viewer drew no recording"
                shutil.copy(path, Path(__file__).resolve().parents[2] / "docs" / "console-review.png")
        finally:
            b.close()


def _green_pixels(png) -> int:
    """Pixels of a screenshot within 30 of the recordings' GREEN in every channel."""
    import numpy as np
    from matplotlib.image import imread

    from uvms.recording.palette import GREEN

    rgb = imread(str(png))[..., :3] * 255.0
    return int(np.sum(np.all(np.abs(rgb - np.array(GREEN)) < 30, axis=-1)))
