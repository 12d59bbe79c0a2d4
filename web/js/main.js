// uvms console: the page's entry point (index.html loads it as an ES module; no build step, uPlot
// is vendored). Each concern is a module of web/js/:
//   state.js       what the page knows (window.uvms, read by the tests), helpers
//   session.js     the session and the one request wrapper (CSRF, client id, X-Seq, X-Sent-Ms)
//   api.js         REST requests of the console, result lines
//   telemetry.js   the telemetry websocket (bus/frames.py frames), status, link chips
//   plots.js       sample buffers and live plots
//   alarms.js      breaches, near-breaches, announcements, alarms, events
//   lease.js       who is logged in, roles, the pilot lease and its heartbeat
//   ops.js         e-stop, hold-to-arm, disarm, reset, pause
//   trajectory.js  trajectory and force forms, preview, send, keyboard jog
//   gamepad.js     a standard gamepad: jog and force trim behind a dead-man button
//   panel.js       the panel map
//   scene.js       the 3D view: camera presets, waypoints picked there
//   params.js      the controller's live parameters
//   faults.js      the simulator's live faults
//   admin.js       users and the audit log (admins)
//   recordings.js  recorded live runs
import { Session } from "./session.js";
import * as admin from "./admin.js";
import { announce } from "./alarms.js";
import { api, reasonsOf, toLogin } from "./api.js";
import * as faults from "./faults.js";
import * as gamepad from "./gamepad.js";
import * as lease from "./lease.js";
import * as ops from "./ops.js";
import * as panel from "./panel.js";
import * as params from "./params.js";
import { buildPlots, newCols, redraw } from "./plots.js";
import { loadRecordings } from "./recordings.js";
import * as scene from "./scene.js";
import { $, S } from "./state.js";
import * as telemetry from "./telemetry.js";
import * as trajectory from "./trajectory.js";

// Plots at up to 30 Hz (frames arrive at 50 Hz, samples at 100 Hz), slower when a redraw is
// costly (a laptop without a GPU, a busy machine): the plots take at most 1/DRAW_SHARE of the
// page's thread, so the heartbeat, the e-stop and the inputs never queue behind them.
const REDRAW_MS = 1000 / 30, REDRAW_MAX_MS = 500, DRAW_SHARE = 8;
let lastDraw = 0, drawMs = 0;
function loop(now) {
  const every = Math.min(REDRAW_MAX_MS, Math.max(REDRAW_MS, DRAW_SHARE * drawMs));
  if (now - lastDraw >= every - 2) {
    lastDraw = now;
    const t0 = performance.now();
    redraw();
    panel.drawPanel();
    drawMs = 0.8 * drawMs + 0.2 * (performance.now() - t0);  // smoothed cost of one redraw
    S.redrawHz = 1000 / every;
  }
  requestAnimationFrame(loop);
}

async function main() {
  for (const m of [telemetry, lease, ops, trajectory, gamepad, panel, scene, params, faults, admin]) m.init();
  // logged in? (else to the login page); a one-time password is changed there first
  let ses;
  try { ses = await Session.load(); } catch (err) {
    announce("bad", `No answer from the server (${err}): is the console running? Reload to try again.`); return;
  }
  if (ses.status === 401 || (ses.ok && ses.data.must_change_password)) { toLogin(); return; }
  if (!ses.ok) { announce("bad", `session: ${reasonsOf(ses)}`); return; }
  lease.showMe();
  lease.showPilot(null, null);
  lease.refreshLease();
  const res = await api("GET", "/api/description");
  S.desc = res.data;
  $("scenario").textContent = `${S.desc.scenario} (${S.desc.preset})`;
  panel.centreOn(S.desc);
  S.cols = newCols(S.desc);
  buildPlots();
  scene.show(S.desc);
  telemetry.connect();
  trajectory.loadReference();
  params.loadParams();
  faults.loadFaults();
  setInterval(faults.refreshFaults, 5000);  // a live fault that ends on its own leaves the list
  loadRecordings();
  setInterval(loadRecordings, 5000);
  if (S.me.role === "admin") {
    admin.loadUsers(); admin.loadAudit();
    setInterval(admin.loadAudit, 2000);
  }
  requestAnimationFrame(loop);
}

main();
