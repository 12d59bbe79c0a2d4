"""The page's forms and readouts at a laptop's 1366 x 768 (issue 14 item 5), in real chromium,
as the operator op in control, against a real console, controller and plant (tank scenario):

- every control inside the window: no horizontal overflow, every visible button, input, select
  and text area inside the window's width and inside every box that clips it, and every
  parameter's "set" button the topmost element at its centre once scrolled to (nothing covers it);
- the parameters grouped (server/description.py GROUPS), each row with a label, not its key;
- the force readout there and updating with the samples (the force shown is one the page
  received, the margin is the one of that sample's band and positive while the controller tracks);
- the position and orientation error plots in mm and mrad with at least three labelled ticks;
- a value beyond the robot description's limit (force_max_N far above the robot's ceiling)
  refused through the page by the server, naming the key, the limit with its unit and what to do,
  and nothing changed.

Every wait is on the page's state, with ceilings that only end a hang on a loaded machine."""

from __future__ import annotations

import pytest
from test_console_browser import ARGS, ARTIFACTS, BROWSER_MAX_SPEED, CHROMIUM, CEILING_MS, CEILING_S, js, login, settle, wait_js  # noqa: F401

from console_helpers import started_system  # noqa: E402  (tests/server, put on sys.path by the import above)

W, H = 1366, 768

#: every visible control whose box leaves the window or a box that clips it (overflow not visible)
OUTSIDE = """(() => {
  const out = [], W = window.innerWidth;
  for (const e of document.querySelectorAll('button, input, select, textarea')) {
    const r = e.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) continue;  // not shown (another role's, another form's)
    const name = e.id || (e.dataset && (e.dataset.apply || e.dataset.key)) || e.outerHTML.slice(0, 60);
    if (r.left < -0.5 || r.right > W + 0.5) { out.push(name + ' outside the window: ' + r.left + '..' + r.right); continue; }
    for (let a = e.parentElement; a && a !== document.body; a = a.parentElement) {
      const ox = getComputedStyle(a).overflowX;
      if (ox === 'visible') continue;
      const b = a.getBoundingClientRect();
      if (r.left < b.left - 0.5 || r.right > b.right + 0.5) { out.push(name + ' clipped by ' + (a.id || a.className)); break; }
    }
  }
  return out;
})()"""

#: every parameter's set button, scrolled to: the element at its centre is the button
COVERED_SET_BUTTONS = """(() => {
  const out = [];
  const buttons = [...document.querySelectorAll('#params button[data-apply]')];
  for (const b of buttons) {
    b.scrollIntoView({block: 'center', inline: 'nearest'});
    const r = b.getBoundingClientRect();
    const top = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
    if (top !== b) out.push(b.dataset.apply + ' under ' + (top ? top.tagName + '#' + top.id + '.' + top.className : 'nothing'));
  }
  window.scrollTo(0, 0);
  return [buttons.length, out];
})()"""


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    with started_system(tmp_path_factory.mktemp("forms"), scenario="tank", viser=False, record=False,
                        lease_s=15.0, max_speed=BROWSER_MAX_SPEED) as s:
        yield s


@pytest.fixture(scope="module")
def page(system):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            ctx = b.new_context(viewport={"width": W, "height": H})
            pg = ctx.new_page()
            pg.set_default_timeout(CEILING_MS)
            pg.errors = []
            pg.on("pageerror", lambda e: pg.errors.append(str(e)))
            login(pg, system, "op")
            yield pg
        finally:
            b.close()


def test_at_1366_every_control_is_reachable_and_the_parameters_are_grouped(system, page):
    settle(system, page)  # op in control, the controller armed and tracking
    wait_js(page, "document.querySelectorAll('#params tr[data-key]').length >= 40", CEILING_S, "the parameter rows")
    assert js(page, "window.innerWidth") == W
    assert js(page, "document.documentElement.scrollWidth") <= W, "the page scrolls sideways"
    assert js(page, OUTSIDE) == []
    n, covered = js(page, COVERED_SET_BUTTONS)
    assert n == js(page, "document.querySelectorAll('#params tr[data-key]').length") and covered == [], covered

    # grouped, in the server's order, every row labelled for a pilot (the key only in its title)
    groups = js(page, "[...document.querySelectorAll('#params tbody')].map(t => t.dataset.group)")
    served = system.admin().get("/api/params").json()
    assert groups == [g for g in served["groups"] if any(m["group"] == g for m in served["meta"].values())]
    assert {"Force band", "Force envelope", "Position envelope (y, z)", "Approach", "Design assumptions"} <= set(groups)
    rows = js(page, "[...document.querySelectorAll('#params tr[data-key]')].map(r => [r.dataset.key, "
                    "r.querySelector('.p-label').firstChild.textContent, r.querySelectorAll('td')[2].textContent, "
                    "r.closest('tbody').dataset.group, r.title])")
    for key, label, unit, group, title in rows:
        assert label and label != key and key in title, (key, label)
        assert group == served["meta"][key]["group"] and unit == served["meta"][key]["unit"], key
    fmax = {r[0]: r for r in rows}["performance.force_max_N"]
    assert fmax[1] == "ceiling f_max" and fmax[2] == "N" and fmax[3] == "Force band"
    desc = system.admin().get("/api/description").json()
    rng = js(page, "document.querySelector(\"tr[data-key='performance.force_max_N'] .p-range\").textContent")
    assert rng == f"{desc['force_min_N']:g} to {desc['force_max_N']:g} N (robot)", rng
    page.screenshot(path=str(ARTIFACTS / "console-1366.png"), timeout=90_000, full_page=True)
    assert not page.errors, page.errors


def test_the_force_readout_shows_the_received_force_its_band_and_margin(system, page):
    settle(system, page)
    u0 = int(js(page, "document.querySelector('#force-readout').dataset.updates || 0"))
    wait_js(page, f"+document.querySelector('#force-readout').dataset.updates > {u0 + 30}", CEILING_S, "the readout updates")
    got = js(page, """(() => {
      const el = document.querySelector('#force-readout'), c = window.uvms.cols;
      const f = +el.dataset.f, m = +el.dataset.margin;
      // the sample the readout shows: the latest one of the buffers with that filtered force
      let k = c.ff.length - 1; while (k >= 0 && c.ff[k] !== f) k--;
      return {k, f, m, level: el.dataset.level, cls: el.className, shown: document.querySelector('#ro-f').textContent,
              e: k >= 0 ? c.e[0][k] : null, lo: k >= 0 ? c.lo[0][k] : null, hi: k >= 0 ? c.hi[0][k] : null,
              fd: k >= 0 ? c.fd[k] : null, band: document.querySelector('#ro-band').textContent,
              lims: [document.querySelector('#ro-lim-lo').textContent, document.querySelector('#ro-lim-hi').textContent],
              visible: el.getBoundingClientRect().height > 40, big: parseFloat(getComputedStyle(document.querySelector('#ro-f')).fontSize)};
    })()""")
    assert got["k"] >= 0, got  # a force the page received
    assert got["shown"] == f"{got['f']:.2f}"
    assert got["m"] == pytest.approx(min(got["e"] - got["lo"], got["hi"] - got["e"]), abs=1e-9)
    # tracking, the force error lies inside its band (eq. 11): a positive margin, no breach shown
    assert got["m"] > 0 and got["level"] in ("ok", "near") and got["level"] in got["cls"], got
    assert got["band"] == f"[{got['fd'] + got['lo']:.2f}, {got['fd'] + got['hi']:.2f}] N", got
    desc = system.admin().get("/api/description").json()
    assert got["lims"] == [f"{desc['force_min_N']:.2f} N", f"{desc['force_max_N']:.2f} N"]
    assert got["visible"] and got["big"] >= 28, got  # a large readout, on screen
    # it follows the samples: later, the readout shows a later sample
    t0 = js(page, "window.uvms.cols.t[window.uvms.cols.t.length - 1]")
    wait_js(page, f"window.uvms.cols.t[window.uvms.cols.t.length - 1] > {t0} + 0.5", CEILING_S, "0.5 s of samples")
    k1 = js(page, "(() => { const c = window.uvms.cols, f = +document.querySelector('#force-readout').dataset.f;"
                  " let k = c.ff.length - 1; while (k >= 0 && c.ff[k] !== f) k--; return k >= 0 ? c.t[k] : null; })()")
    assert k1 is not None and k1 > t0 - 0.2


def test_error_plots_are_in_mm_and_mrad_with_at_least_three_ticks(system, page):
    settle(system, page)
    wait_js(page, "window.uvms.plots.y.data[0].length > 50", CEILING_S, "the e_y plot's data")
    for ch, i in (("y", 1), ("z", 2), ("o1", 3)):
        got = js(page, f"""(() => {{ const u = window.uvms.plots.{ch}, n = u.data[0].length, c = window.uvms.cols;
          const k = c.t.lastIndexOf(u.data[0][n - 1]);
          return {{plot: u.data[1][n - 1], si: c.e[{i}][k], hi: u.data[3][n - 1], hiSi: c.hi[{i}][k],
                   ticks: u.axes[1]._values, label: u.series[1].label,
                   title: document.querySelector('#plot-{ch} .plot-title').textContent}}; }})()""")
        assert got["plot"] == pytest.approx(1000 * got["si"], rel=1e-9, abs=1e-12), got
        assert got["hi"] == pytest.approx(1000 * got["hiSi"], rel=1e-9), got
        unit = "mm" if ch in ("y", "z") else "mrad"
        assert f"({unit})" in got["label"] and unit in got["title"], got
        assert len(got["ticks"]) >= 3 and len(set(got["ticks"])) == len(got["ticks"]), got


def test_a_force_ceiling_beyond_the_robot_limit_is_refused_through_the_page(system, page):
    settle(system, page)
    desc = system.admin().get("/api/description").json()
    before = system.admin().get("/api/params").json()["params"]
    key = "performance.force_max_N"
    sent = 10 * desc["force_max_N"]
    box = page.locator(f"input[data-key='{key}']")
    box.scroll_into_view_if_needed()
    box.fill(f"{sent:g}")
    page.click(f"button[data-apply='{key}']")
    wait_js(page, "document.querySelector('#params-result').textContent.includes('refused')", CEILING_S, "the refusal")
    text = page.locator("#params-result").inner_text()
    assert "ceiling f_max (performance.force_max_N) refused, nothing changed" in text, text
    assert f"{key}: {sent:g} N is above the highest allowed value {desc['force_max_N']:g} N" in text, text
    assert f"enter at most {desc['force_max_N']:g} N" in text, text
    assert float(box.input_value()) == before[key]  # the value put back
    assert system.admin().get("/api/params").json()["params"] == before
    audit = [a for a in system.audit() if a.get("what") == "params set"]
    assert audit and audit[-1]["outcome"] == "refused" and "is above" in audit[-1]["why"], audit[-1:]


def test_a_fault_is_refused_then_injected_through_the_faults_card(system, page):
    """The Faults card (web/js/faults.js): the form is the plant's (this robot's thrusters), a bad
    value is refused naming its key and nothing is injected, a good one is injected at the plant's
    time now and listed with who injected it."""
    settle(system, page)
    wait_js(page, "document.querySelectorAll('#fault-kind option').length >= 10", CEILING_S, "the fault kinds")
    page.select_option("#fault-kind", "thruster-efficiency")
    wait_js(page, "!!document.querySelector('#fault-f-thruster')", CEILING_S, "the kind's fields")
    opts = js(page, "[...document.querySelectorAll('#fault-f-thruster option')].map(o => o.textContent)")
    assert opts == ["h_aft_stbd", "h_aft_port", "lateral", "vertical"], opts
    page.select_option("#fault-f-thruster", "lateral")
    page.fill("#fault-f-efficiency", "1.5")
    page.fill("#fault-f-duration_s", "2")
    page.click("#fault-inject")
    wait_js(page, "document.querySelector('#faults-result').textContent.includes('refused')", CEILING_S, "the refusal")
    text = page.locator("#faults-result").inner_text()
    assert "thruster-efficiency refused, nothing injected" in text and "fault.efficiency: must be >= 0 and < 1" in text, text
    assert "thruster-efficiency" not in page.locator("#faults-live").inner_text()
    page.fill("#fault-f-efficiency", "0.5")
    page.click("#fault-inject")
    wait_js(page, "document.querySelector('#faults-result').textContent.includes('injected at t =')", CEILING_S, "the injection")
    live = page.locator("#faults-live").inner_text()
    assert "thruster-efficiency lateral at 0.5 x from t =" in live and "injected by op" in live, live
    audit = [a for a in system.audit() if a.get("what") == "fault inject" and a.get("who") == "op"]
    assert [a["outcome"] for a in audit[-2:]] == ["refused", "accepted"], audit[-2:]
    assert not page.errors, page.errors
