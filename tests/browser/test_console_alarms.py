"""Link truth and alarms in a real browser (Debian's chromium through Playwright) against a real
console, controller and plant: a nominal run's Alarms card stays empty and nothing is stale; a
stalled plant (SIGSTOP) greys the page, says "stale" and raises exactly one alarm; SIGCONT
brings the data back and clears it; the operator acknowledges it from the card (audited)."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "server"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from console_helpers import started_system  # noqa: E402
from test_console_browser import ARTIFACTS, CHROMIUM, browser, js, open_page, wait_js  # noqa: E402,F401

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists() and not os.environ.get("CI"),
                                reason=f"no chromium at {CHROMIUM} (in CI a missing browser fails)")

#: the bound on any wait: it ends a hang, it is not a speed (the page waits on the event itself)
CEILING_S = 120.0
ACTIVE = "document.querySelectorAll('#alarms li.active').length"


def raised(system) -> int:
    """Alarms raised so far, an alarm back before its ack (the same alarm again) included."""
    c = system.admin().get("/api/alarms").json()["counts"]
    return c["raised"] + c["repeats"]


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    # lockstep (the harness's default: a loaded machine slows the run down instead of degrading
    # the control); the harness arms the controller (the test is about links, not arming)
    with started_system(tmp_path_factory.mktemp("alarms-browser"), scenario="tank", viser=False, record=False,
                        arm=True, lease_s=15.0) as s:
        yield s


def test_a_stalled_plant_greys_the_page_and_raises_one_alarm_until_it_runs_again(system, browser):
    pg = open_page(browser, system, "op")
    wait_js(pg, "window.uvms.frames > 20 && window.uvms.ages && !window.uvms.stale", CEILING_S, "fresh frames")
    # nothing active (on a loaded machine the start itself may have raised one, since cleared: a
    # real stall; the nominal run's empty card is tests/server/test_server_alarms.py's)
    wait_js(pg, f"{ACTIVE} === 0", CEILING_S, "no active alarm")
    assert "old" in pg.locator("#st-age").inner_text()
    before = raised(system)
    last_id = max((a["id"] for a in system.admin().get("/api/alarms").json()["alarms"]), default=0)
    plant = system.procs["plant"]
    plant.send_signal(signal.SIGSTOP)
    try:
        wait_js(pg, f"window.uvms.stale && document.body.classList.contains('stale') && {ACTIVE} === 1",
                CEILING_S, "stale page and one alarm")
        assert "STALE" in pg.locator("#st-age").inner_text()
        assert "STALE" in pg.locator("#stale-banner").inner_text()
        assert "plant" in pg.locator("#alarms li.active").inner_text()
        # the plant's alarm, not another whose text names the plant
        assert [a["kind"] for a in system.admin().get("/api/alarms").json()["alarms"] if a["active"]] == ["plant"]
        # greyed: the plots and the status chips that come from the plant
        assert js(pg, "getComputedStyle(document.getElementById('center')).filter").startswith("grayscale")
        pg.screenshot(path=str(ARTIFACTS / "console-stale-plant.png"))
        # the stall goes on: still one alarm (its knock-ons under it), the page still stale
        wait_js(pg, "window.uvms.ages.state > 4", CEILING_S, "4 s of stall")
        assert js(pg, ACTIVE) == 1
        assert raised(system) == before + 1, system.admin().get("/api/alarms").json()
    finally:
        plant.send_signal(signal.SIGCONT)
    try:
        wait_js(pg, f"!window.uvms.stale && !document.body.classList.contains('stale') && {ACTIVE} === 0",
                CEILING_S, "fresh again, the alarm cleared")
    except AssertionError as e:
        # what the page and the board show, to tell a stale page from an alarm that stayed
        raise AssertionError(f"{e}; page stale={js(pg, 'window.uvms.stale')} ages={js(pg, 'window.uvms.ages')} "
                             f"active={pg.locator('#alarms').inner_text()!r}; "
                             f"board={system.admin().get('/api/alarms').json()}; status={system.status()}") from None
    assert pg.locator("#stale-banner").is_hidden()
    # cleared but not yet acknowledged: listed, with its button; the operator acknowledges it
    new = [x for x in system.admin().get("/api/alarms").json()["alarms"] if x["id"] > last_id]
    assert len(new) == 1 and not new[0]["active"] and new[0]["acked_by"] is None, new  # the stall's, cleared
    alarm_id = new[0]["id"]
    li = pg.locator(f"#alarms li.cleared.unacked[data-id='{alarm_id}']")
    assert li.count() == 1, pg.locator("#alarms").inner_text()
    li.locator("button.a-ack").click()
    wait_js(pg, f"!document.querySelector(\"#alarms li.unacked[data-id='{alarm_id}']\")", CEILING_S, "acknowledged")
    assert any(e["who"] == "op" and e["what"] == f"alarm ack #{alarm_id}" and e["outcome"] == "accepted"
               for e in system.audit())
    assert raised(system) == before + 1, system.admin().get("/api/alarms").json()
    assert not pg.errors, pg.errors
