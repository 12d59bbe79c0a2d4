// uvms console: live plots, status, operator entry. Plain JS, no build step; uPlot is vendored.
"use strict";

const WINDOW_S = 20;          // plotted time window, s of source time
const MAX_POINTS = 2400;      // bounded buffers (100 Hz x 24 s)
const NEAR = 0.8;             // near-breach: |e| beyond this fraction of its bound
const CH = ["f", "y", "z", "o1", "o2", "o3"];
const $ = (id) => document.getElementById(id);

const S = {                   // everything the page knows (window.uvms, read by the tests)
  desc: null, frames: 0, samples: 0, lastT: null, lastFrameWall: 0, ws: null, wsUp: false,
  status: null, target: null, tool: null, trail: [], pathPts: [], previewPts: null,
  waypoints: [], levels: {}, plots: {}, cols: null, dirty: false, eventsSeen: 0, paused: false,
  me: Session.me,             // who is logged in here: user, role, clientId
  pilot: null,                // who holds control (the lease), from the frames' status
  leaseRequest: null,         // a pending takeover request
  holding: false,             // this page (its client id) holds control
  heartbeats: 0,              // heartbeats sent on the telemetry websocket
};
window.uvms = S;

// ------------------------------------------------------------------------------------------
// buffers and plots

function newCols(desc) {
  const nz = desc.dofs.length, ntau = desc.tau_max.length, nthr = desc.thrusters.thrust_max_N.length;
  const arr = (n) => Array.from({ length: n }, () => []);
  return { t: [], f: [], fd: [], flo: [], fhi: [], fmin: [], fmax: [], ff: [],
           e: arr(6), lo: arr(6), hi: arr(6), ez: arr(nz), rzn: arr(nz), rzp: arr(nz),
           tau: arr(ntau), thr: arr(nthr), p100: [], m100: [] };
}

function allArrays(c) {
  const out = [c.t, c.f, c.fd, c.flo, c.fhi, c.fmin, c.fmax, c.ff, c.p100, c.m100];
  for (const k of ["e", "lo", "hi", "ez", "rzn", "rzp", "tau", "thr"]) out.push(...c[k]);
  return out;
}

function pushSample(s) {
  const c = S.cols, d = S.desc;
  if (S.lastT !== null && s.t < S.lastT - 1.0) {  // the source restarted: start the plots afresh
    S.cols = newCols(d);
    return pushSample(s);
  }
  c.t.push(s.t); c.f.push(s.f); c.fd.push(s.fd); c.ff.push(s.ff);
  c.flo.push(s.fd + s.lo[0]); c.fhi.push(s.fd + s.hi[0]);
  c.fmin.push(d.force_min_N); c.fmax.push(d.force_max_N); c.p100.push(100); c.m100.push(-100);
  for (let i = 0; i < 6; i++) { c.e[i].push(s.e[i]); c.lo[i].push(s.lo[i]); c.hi[i].push(s.hi[i]); }
  for (let i = 0; i < c.ez.length; i++) {
    c.ez[i].push(s.ez[i] ?? null); c.rzn[i].push(s.rz[i] != null ? -s.rz[i] : null); c.rzp[i].push(s.rz[i] ?? null);
  }
  for (let i = 0; i < c.tau.length; i++) {
    const lim = d.tau_max[i];
    c.tau[i].push(s.tau.length && lim > 0 ? 100 * s.tau[i] / lim : null);
  }
  const tm = d.thrusters.thrust_max_N;
  for (let j = 0; j < c.thr.length; j++) c.thr[j].push(s.u.length ? 100 * s.u[j] / (tm[j] || 1) : null);
  S.lastT = s.t; S.samples++;
  if (c.t.length > MAX_POINTS) {
    const cut = c.t.length - MAX_POINTS + 200;
    for (const a of allArrays(c)) a.splice(0, cut);
  }
  levelCheck(s);
}

const GREY = "rgba(160,160,160,0.9)", BAND = "rgba(150,150,150,0.18)";
const TAB10 = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];

function mkPlot(el, series, bands, height) {
  const w = Math.max(200, el.clientWidth - 10);
  const opts = {
    width: w, height: height || 150, series: [{ label: "t (s)" }, ...series], bands: bands || [],
    scales: { x: { time: false } }, legend: { show: true, live: false },
    axes: [{ stroke: "#8a93a3", grid: { stroke: "#2c323d" } }, { stroke: "#8a93a3", grid: { stroke: "#2c323d" }, size: 50 }],
    cursor: { show: false },
  };
  const data = [[], ...series.map(() => [])];
  const u = new uPlot(opts, data, el);
  u._visible = true;
  new IntersectionObserver((entries) => {  // draw only what is on screen (redrawing is the page's cost)
    for (const e of entries) { u._visible = e.isIntersecting; if (u._visible) S.dirty = true; }
  }).observe(el);
  new ResizeObserver(() => {  // follow the card's width
    const nw = Math.max(200, el.clientWidth - 10);
    if (Math.abs(nw - u.width) > 2) u.setSize({ width: nw, height: u.height });
  }).observe(el);
  return u;
}

function buildPlots() {
  const d = S.desc;
  S.plots.force = mkPlot($("plot-force"), [
    { label: "f (true)", stroke: "#d62728", width: 2 },
    { label: "f_d", stroke: "#2ca02c", width: 2 },
    { label: "f_d + lo_f", stroke: GREY, width: 1 },
    { label: "f_d + hi_f", stroke: GREY, width: 1 },
    { label: "f_min", stroke: "#8b0000", width: 1.5, dash: [6, 4] },
    { label: "f_max", stroke: "#8b0000", width: 1.5, dash: [6, 4] },
    { label: "f filtered", stroke: "#e67814", width: 1 },
  ], [{ series: [4, 3], fill: BAND }], 190);
  const chanPlot = (id, name, unit) => mkPlot($(id), [
    { label: `e_${name} (${unit})`, stroke: "#d62728", width: 1.5 },
    { label: "lo", stroke: GREY, width: 1 }, { label: "hi", stroke: GREY, width: 1 },
  ], [{ series: [3, 2], fill: BAND }], 120);
  const units = { f: "N", y: "m", z: "m", o1: "-", o2: "-", o3: "-" };
  for (const c of ["y", "z", "o1", "o2", "o3"]) S.plots[c] = chanPlot(`plot-${c}`, c, units[c]);
  S.plots.ef = chanPlot("plot-force-err", "f", "N");
  const vg = $("vel-grid");
  S.plots.vel = d.dofs.map((dof, i) => {
    const el = document.createElement("div");
    el.className = "plot"; el.id = `plot-vel-${i + 1}`; el.dataset.channel = `zeta_${i + 1}`;
    const unit = ["u", "v", "w"].includes(dof) ? "m/s" : "rad/s";
    el.innerHTML = `<div class="plot-title">e_zeta_${i + 1} ${dof} (${unit})</div>`;
    vg.appendChild(el);
    return mkPlot(el, [{ label: "e", stroke: "#d62728", width: 1.2 },
                       { label: "-rho", stroke: GREY, width: 1 }, { label: "rho", stroke: GREY, width: 1 }],
                  [{ series: [3, 2], fill: BAND }], 95);
  });
  const tauNames = ["X", "Y", "Z", "K", "M", "N", ...d.dofs.filter((x) => x.startsWith("q")).map((q) => `tau_${q}`)];
  S.tauIdx = d.tau_max.map((lim, i) => i).filter((i) => d.tau_max[i] > 0);
  S.plots.tau = mkPlot($("plot-tau"), [
    ...S.tauIdx.map((i, k) => ({ label: tauNames[i] || `tau_${i + 1}`, stroke: TAB10[k % 10], width: 1 })),
    { label: "+limit", stroke: "#8b0000", width: 1.5, dash: [6, 4] }, { label: "-limit", stroke: "#8b0000", width: 1.5, dash: [6, 4] },
  ], [], 150);
  S.plots.thr = mkPlot($("plot-thr"), [
    ...d.thrusters.thrust_max_N.map((_, j) => ({ label: `u_${j + 1}`, stroke: TAB10[j % 10], width: 1 })),
    { label: "+limit", stroke: "#8b0000", width: 1.5, dash: [6, 4] }, { label: "-limit", stroke: "#8b0000", width: 1.5, dash: [6, 4] },
  ], [], 150);
}

function windowed(c) {
  // the last WINDOW_S seconds of every column
  const t = c.t, n = t.length;
  if (!n) return null;
  const t0 = t[n - 1] - WINDOW_S;
  let i = 0;
  while (i < n && t[i] < t0) i++;
  return (a) => a.slice(i);
}

function redraw() {
  if (!S.dirty || !S.cols) return;
  S.dirty = false;
  const c = S.cols, w = windowed(c);
  if (!w) return;
  const t = w(c.t);
  const set = (u, cols) => { if (u._visible) u.setData([t, ...cols()]); };
  set(S.plots.force, () => [w(c.f), w(c.fd), w(c.flo), w(c.fhi), w(c.fmin), w(c.fmax), w(c.ff)]);
  const idx = { y: 1, z: 2, o1: 3, o2: 4, o3: 5 };
  for (const k in idx) set(S.plots[k], () => [w(c.e[idx[k]]), w(c.lo[idx[k]]), w(c.hi[idx[k]])]);
  set(S.plots.ef, () => [w(c.e[0]), w(c.lo[0]), w(c.hi[0])]);
  S.plots.vel.forEach((p, i) => set(p, () => [w(c.ez[i]), w(c.rzn[i]), w(c.rzp[i])]));
  set(S.plots.tau, () => [...S.tauIdx.map((i) => w(c.tau[i])), w(c.p100), w(c.m100)]);
  set(S.plots.thr, () => [...c.thr.map((a) => w(a)), w(c.p100), w(c.m100)]);
  $("plot-force").dataset.n = String(S.samples);
  $("plot-force").dataset.points = String(t.length);
}

const REDRAW_MS = 1000 / 30;  // plots at 30 Hz (frames arrive at 50 Hz, samples at 100 Hz)
let lastDraw = 0;
function loop(now) {
  if (now - lastDraw >= REDRAW_MS - 2) {
    lastDraw = now;
    redraw();
    drawPanel();
  }
  requestAnimationFrame(loop);
}

// ------------------------------------------------------------------------------------------
// breach / near-breach: colour the plot, announce the change

function level(e, lo, hi) {
  const bound = e >= 0 ? hi : -lo;
  if (!(bound > 0)) return 0;
  const frac = Math.abs(e) / bound;
  return frac >= 1 ? 2 : frac >= NEAR ? 1 : 0;
}

function setLevel(key, el, lv, text) {
  const prev = S.levels[key] || 0;
  S.levels[key] = lv;
  if (el) { el.classList.toggle("near", lv === 1); el.classList.toggle("breach", lv === 2); }
  if (lv > prev) announce(lv === 2 ? "bad" : "warn", lv === 2 ? `BREACH: ${text}` : `Near-breach: ${text}`);
}

function levelCheck(s) {
  const ids = { f: ["plot-force", "plot-force-err"], y: ["plot-y"], z: ["plot-z"], o1: ["plot-o1"], o2: ["plot-o2"], o3: ["plot-o3"] };
  CH.forEach((c, i) => {
    const lv = level(s.e[i], s.lo[i], s.hi[i]);
    const bound = s.e[i] >= 0 ? s.hi[i] : -s.lo[i];
    const text = `e_${c} at ${Math.round(100 * Math.abs(s.e[i]) / (bound || 1))} % of its bound`;
    ids[c].forEach((id, k) => setLevel(k ? `${c}#${k}` : c, $(id), lv, text));
  });
  for (let i = 0; i < s.ez.length; i++) {
    const lv = level(s.ez[i], -s.rz[i], s.rz[i]);
    setLevel(`zeta_${i + 1}`, $(`plot-vel-${i + 1}`), lv, `e_zeta_${i + 1} at ${Math.round(100 * Math.abs(s.ez[i]) / (s.rz[i] || 1))} % of rho_zeta`);
  }
}

let announceTimer = null;
function announce(kind, text) {
  const el = $("announce");
  el.textContent = text;
  el.className = `announce ${kind}`;
  clearTimeout(announceTimer);
  announceTimer = setTimeout(() => el.classList.add("hidden"), 6000);
}

// ------------------------------------------------------------------------------------------
// the telemetry websocket

function connect() {
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host +
              `/ws/telemetry?name=${encodeURIComponent(S.me.user || "browser")}&client=${S.me.clientId}`;
  const ws = new WebSocket(url);
  S.ws = ws;
  ws.onopen = () => { S.wsUp = true; if (S.holding) heartbeat(); };
  ws.onclose = async () => {
    S.wsUp = false;
    // refused (the session ended?) or lost: check the session, then try again
    const res = await Session.load().catch(() => null);
    if (res && res.status === 401) { toLogin(); return; }
    setTimeout(connect, 1000);
  };
  ws.onerror = () => ws.close();
  ws.onmessage = (ev) => {
    const fr = JSON.parse(ev.data);
    S.frames++; S.lastFrameWall = performance.now();
    for (const s of fr.samples) pushSample(s);
    if (fr.samples.length) S.dirty = true;
    if (fr.tool) { S.tool = fr.tool; S.trail.push([fr.tool[1], fr.tool[2]]); if (S.trail.length > 200) S.trail.shift(); }
    if (fr.target) S.target = fr.target;
    if (fr.picked && fr.picked.seq !== S.pickedSeq) pickedIn(fr.picked);
    if (fr.events) fr.events.forEach(addEvent);
    if (fr.status) showStatus(fr.status);
    $("st-t").textContent = fr.t_s.toFixed(2);
  };
}

function chip(id, state) {
  const el = $(id);
  el.classList.toggle("up", state === true);
  el.classList.toggle("down", state === false);
}

function showStatus(st) {
  S.status = st;
  $("st-state").textContent = st.controller_state ?? "?";
  $("st-mode").textContent = st.mode ?? "?";
  $("st-armed").textContent = st.armed ? "yes" : "no";
  chip("chip-armed", st.armed);
  $("st-rate").textContent = st.loop_rate_hz.toFixed(0);
  $("st-rtf").textContent = st.real_time_factor.toFixed(2);
  showPilot(st.pilot || null, st.lease_request || null);
  chip("link-bus", st.links.server_bus === "up");
  chip("link-controller", st.links.controller_alive);
  chip("link-plant", st.links.plant_alive);
  const latched = st.controller_state === "estop";
  $("estop").classList.toggle("latched", latched);
  $("estop").textContent = latched ? "E-STOP LATCHED (reset)" : "E-STOP";
  $("chip-state").classList.toggle("down", latched || st.controller_state === "breach-safe");
  S.paused = st.paused;
  $("pause").textContent = st.paused ? "Resume" : "Pause";
  const ul = $("alarms");
  ul.innerHTML = "";
  for (const a of st.alarms) {
    const li = document.createElement("li");
    li.className = a.severity; li.textContent = a.text;
    ul.appendChild(li);
  }
  if (!st.alarms.length) ul.innerHTML = '<li class="info">none</li>';
}

function addEvent(e) {
  S.eventsSeen++;
  const ul = $("events");
  const li = document.createElement("li");
  li.className = e.severity;
  li.textContent = `t=${(e.t_s ?? 0).toFixed(2)} [${e.source}] ${e.text}`;
  ul.prepend(li);
  while (ul.children.length > 100) ul.lastChild.remove();
  if (e.kind === "breach") announce("bad", e.text);
}

setInterval(() => {  // browser-server link: open socket and a frame within the last second
  chip("link-browser", S.wsUp && performance.now() - S.lastFrameWall < 1000);
}, 250);

// ------------------------------------------------------------------------------------------
// REST helpers

function toLogin() { location.replace("/login.html"); }

// every request goes through Session.api (web/session.js): CSRF token, client id, sequence number
// and time on each POST/DELETE; a 401 (the session ended) goes back to the login page
function api(method, path, body, opts) {
  return Session.api(method, path, body, Object.assign({ onLoggedOut: toLogin }, opts || {}))
    .catch((err) => ({ ok: false, status: 0, data: { detail: `no answer from the server (${err}); check the link chips` } }));
}
const reasonsOf = Session.reasonsOf;
S.api = api;  // (the tests drive the page's own requests through it)

function result(id, kind, text) {
  const el = $(id);
  el.className = `result ${kind}`;
  el.textContent = text;
}

// ------------------------------------------------------------------------------------------
// operations

async function op(name) {
  if (!permit(name === "estop" ? "estop" : "pilot")) { result("ops-result", "warn", why(name === "estop" ? "estop" : "pilot")); return null; }
  result("ops-result", "", `${name}: sending...`);
  const res = await api("POST", "/api/ops", { op: name, by: S.me.user || "browser" }, { urgent: name === "estop" });
  const a = res.data || {};
  if (!res.ok) { result("ops-result", "bad", reasonsOf(res)); if (Session.codeOf(res) === "lease") refreshLease(); }
  else result("ops-result", a.accepted === false ? "bad" : a.accepted ? "ok" : "warn", a.text || reasonsOf(res));
  return res;
}
S.op = op;

$("estop").addEventListener("click", () => op("estop"));
$("disarm").addEventListener("click", () => op("disarm"));
$("reset").addEventListener("click", () => op("reset"));
$("pause").addEventListener("click", () => op(S.paused ? "resume" : "pause"));

(function holdToArm() {
  const btn = $("arm"), fill = btn.querySelector(".fill"), HOLD_MS = 1500;
  let t0 = null, raf = null;
  const stop = () => { t0 = null; fill.style.width = "0"; cancelAnimationFrame(raf); };
  const tick = () => {
    if (t0 === null) return;
    const k = (performance.now() - t0) / HOLD_MS;
    fill.style.width = `${Math.min(100, 100 * k)}%`;
    if (k >= 1) { stop(); op("arm"); return; }
    raf = requestAnimationFrame(tick);
  };
  // the hold is measured between the events' own time stamps: a busy page may handle them late
  // and may not draw every animation frame in between
  btn.addEventListener("pointerdown", (e) => { e.preventDefault(); if (!permit("pilot")) return; t0 = e.timeStamp; tick(); });
  btn.addEventListener("pointerup", (e) => {
    if (t0 === null) return;
    const held = e.timeStamp - t0;
    stop();
    if (held >= HOLD_MS) op("arm"); else result("ops-result", "warn", "arming needs a 1.5 s hold");
  });
  for (const ev of ["pointerleave", "pointercancel"]) btn.addEventListener(ev, () => {
    if (t0 !== null) result("ops-result", "warn", "arming needs a 1.5 s hold");
    stop();
  });
})();

// ------------------------------------------------------------------------------------------
// trajectory and force reference

$("traj-type").addEventListener("change", () => {
  for (const k of ["waypoints", "line", "sine", "circle"]) $(`traj-${k}`).classList.toggle("hidden", $("traj-type").value !== k);
  const p = S.tool ? [S.tool[1], S.tool[2]] : [0, 0];
  if (!$("ln-sy").value) { $("ln-sy").value = p[0].toFixed(4); $("ln-sz").value = p[1].toFixed(4);
    $("ln-ey").value = (p[0] + 0.05).toFixed(4); $("ln-ez").value = p[1].toFixed(4); }
  if (!$("cc-cy").value) circleCenterFromTool();
});

function circleCenterFromTool() {
  // what the server does with from_tool: centre = tool - radius (cos phase, sin phase)
  if (!S.tool) return;
  const r = num("cc-r") || 0, ph = num("cc-phase") || 0;
  $("cc-cy").value = (S.tool[1] - r * Math.cos(ph)).toFixed(4);
  $("cc-cz").value = (S.tool[2] - r * Math.sin(ph)).toFixed(4);
}
for (const id of ["cc-from-tool", "cc-r", "cc-phase"]) $(id).addEventListener("input", () => {
  if ($("cc-from-tool").checked) circleCenterFromTool();
  applyRole();
});

const num = (id) => parseFloat($(id).value);

function parsePoints() {
  return $("wp-points").value.split("\n").map((l) => l.trim()).filter(Boolean).map((l) => {
    const v = l.replace(/[\[\]]/g, "").split(/[ ,;]+/).filter(Boolean).map(Number);
    return [v[0], v[1]];
  });
}

function setPoints(pts) {
  S.waypoints = pts;
  $("wp-points").value = pts.map((p) => `${p[0].toFixed(4)}, ${p[1].toFixed(4)}`).join("\n");
}

$("wp-points").addEventListener("input", () => { S.waypoints = parsePoints(); });
$("wp-clear").addEventListener("click", () => { setPoints([]); S.previewPts = null; });

function trajBody() {
  const type = $("traj-type").value;
  let path;
  const fromTool = type === "waypoints" || (type === "line" && $("ln-from-tool").checked) ||
                   (type === "circle" && $("cc-from-tool").checked);
  if (type === "waypoints") path = { type, points_m: parsePoints(), speed_mps: num("wp-speed") };
  else if (type === "line") path = { type, start_m: [num("ln-sy"), num("ln-sz")], end_m: [num("ln-ey"), num("ln-ez")], period_s: num("ln-period") };
  else if (type === "circle") {
    if (fromTool) circleCenterFromTool();
    path = { type, center_m: [num("cc-cy"), num("cc-cz")], radius_m: num("cc-r"), period_s: num("cc-period"),
             phase_rad: num("cc-phase"), clockwise: $("cc-dir").value === "cw", ramp_s: num("cc-ramp") };
  } else path = { type, amplitude_m: [num("sn-ay"), num("sn-az")], frequency_radps: [num("sn-wy"), num("sn-wz")] };
  const force = { type: $("f-type").value, value_N: num("f-value"), amplitude_N: num("f-amp"),
                  frequency_radps: num("f-freq"), step_N: num("f-step"), at_s: num("f-at") };
  return { path, force, from_tool: fromTool, by: S.me.user || "browser" };
}

async function preview() {
  if (!permit("preview")) { result("traj-result", "warn", why("preview")); return null; }
  result("traj-result", "", "previewing...");
  const res = await api("POST", "/api/reference/preview", trajBody());
  if (!res.ok) { S.previewPts = null; result("traj-result", "bad", reasonsOf(res)); return null; }
  S.previewPts = res.data.points_m;
  result("traj-result", res.data.feasible ? "ok" : "bad",
         res.data.feasible ? `preview: ${res.data.duration_s.toFixed(1)} s, feasible` : res.data.reasons.join("\n"));
  return res.data;
}

async function sendTraj(body) {
  if (!permit("pilot")) { result("traj-result", "warn", why("pilot")); return null; }
  result("traj-result", "", "sending...");
  const res = await api("POST", "/api/reference", body || trajBody());
  if (res.ok && res.data.accepted) {
    result("traj-result", "ok", res.data.text);
    S.previewPts = null;
    loadReference();
  } else result("traj-result", res.ok ? "warn" : "bad", res.ok ? res.data.text : reasonsOf(res));
  return res;
}

$("traj-preview").addEventListener("click", preview);
document.querySelectorAll("[data-cam]").forEach((b) => b.addEventListener("click", async () => {
  if (!permit("camera")) return;
  const res = await api("POST", `/api/camera?preset=${b.dataset.cam}`);
  if (!res.ok) announce("warn", `camera: ${reasonsOf(res)}`);
}));
S.preview = preview; S.sendTraj = sendTraj;
$("traj-send").addEventListener("click", () => sendTraj());

async function loadReference() {
  const res = await api("GET", "/api/reference");
  if (!res.ok) return;
  S.pathPts = res.data.points_m;
  const f = res.data.reference.force;
  if (!$("f-value").value) {
    $("f-type").value = f.type; $("f-value").value = f.value_N; $("f-amp").value = f.amplitude_N;
    $("f-freq").value = f.frequency_radps; $("f-step").value = f.step_N; $("f-at").value = f.at_s;
  }
}

// keyboard jog of the target: arrows move it 5 mm (y east left/right, z down up/down)
document.addEventListener("keydown", (e) => {
  const tag = (document.activeElement && document.activeElement.tagName) || "";
  if (["INPUT", "TEXTAREA", "SELECT"].includes(tag) || !S.target) return;
  const d = { ArrowLeft: [-0.005, 0], ArrowRight: [0.005, 0], ArrowUp: [0, -0.005], ArrowDown: [0, 0.005] }[e.key];
  if (!d) return;
  e.preventDefault();
  if (!permit("pilot")) { announce("warn", `jog ignored: ${why("pilot")}`); return; }
  const b = [S.target[0] + d[0], S.target[1] + d[1]];
  S.jogs = (S.jogs || 0) + 1;
  sendTraj({ path: { type: "waypoints", points_m: [b], speed_mps: 0.01 }, from_tool: true,
             by: `${S.me.user || "browser"} (jog)` });
});

// ------------------------------------------------------------------------------------------
// the panel map: y right, z down, 1 cm grid; click to add a waypoint

const VIEW = { cy: 0, cz: 0, half: 0.15 };

function toPx(cv, y, z) {
  const s = cv.width / (2 * VIEW.half);
  return [cv.width / 2 + (y - VIEW.cy) * s, cv.height / 2 + (z - VIEW.cz) * s];
}

function drawPanel() {
  const cv = $("panelmap"), g = cv.getContext("2d");
  g.fillStyle = "#0f1216"; g.fillRect(0, 0, cv.width, cv.height);
  if (S.tool) {  // keep the tool in view
    const [x, y] = toPx(cv, S.tool[1], S.tool[2]);
    if (x < 20 || x > cv.width - 20 || y < 20 || y > cv.height - 20) { VIEW.cy = S.tool[1]; VIEW.cz = S.tool[2]; }
  }
  g.strokeStyle = "#1c2129"; g.lineWidth = 1;
  const s = cv.width / (2 * VIEW.half);
  for (let k = -30; k <= 30; k++) {
    const [x] = toPx(cv, Math.round(VIEW.cy * 100) / 100 + k * 0.01, 0);
    const [, y] = toPx(cv, 0, Math.round(VIEW.cz * 100) / 100 + k * 0.01);
    g.beginPath(); g.moveTo(x, 0); g.lineTo(x, cv.height); g.stroke();
    g.beginPath(); g.moveTo(0, y); g.lineTo(cv.width, y); g.stroke();
  }
  const line = (pts, color, w, dash) => {
    if (!pts || pts.length < 2) return;
    g.strokeStyle = color; g.lineWidth = w; g.setLineDash(dash || []);
    g.beginPath();
    pts.forEach((p, i) => { const [x, y] = toPx(cv, p[0], p[1]); i ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.stroke(); g.setLineDash([]);
  };
  const dot = (p, color, r) => {
    if (!p) return;
    const [x, y] = toPx(cv, p[0], p[1]);
    g.fillStyle = color; g.beginPath(); g.arc(x, y, r, 0, 2 * Math.PI); g.fill();
  };
  line(S.pathPts, "#2f6f2f", 2);
  line(S.previewPts, "#3d8bfd", 2, [5, 4]);
  line(S.tool && S.waypoints.length ? [[S.tool[1], S.tool[2]], ...S.waypoints] : S.waypoints, "#e6a700", 1, [2, 3]);
  S.waypoints.forEach((p) => dot(p, "#e6a700", 3.5));
  line(S.trail, "rgba(214,39,40,0.5)", 1.5);
  dot(S.target, "#2ca02c", 6);
  if (S.tool) dot([S.tool[1], S.tool[2]], "#d62728", 4.5);
  g.fillStyle = "#8a93a3"; g.font = "11px sans-serif";
  g.fillText(`grid 1 cm; view ${(2 * VIEW.half * 100).toFixed(0)} cm wide, centre y=${VIEW.cy.toFixed(3)} z=${VIEW.cz.toFixed(3)} m`, 6, cv.height - 6);
  void s;
}

$("panelmap").addEventListener("click", (e) => {
  if (!permit("preview")) { announce("warn", `waypoint picking: ${why("preview")}`); return; }
  const cv = $("panelmap"), r = cv.getBoundingClientRect();
  const px = (e.clientX - r.left) * cv.width / r.width, py = (e.clientY - r.top) * cv.height / r.height;
  const s = cv.width / (2 * VIEW.half);
  const y = VIEW.cy + (px - cv.width / 2) / s, z = VIEW.cz + (py - cv.height / 2) / s;
  $("traj-type").value = "waypoints"; $("traj-type").dispatchEvent(new Event("change"));
  const pts = parsePoints();
  pts.push([y, z]);
  setPoints(pts);
  preview();
});

// waypoints picked by clicking the panel in the 3D view arrive with the frames
S.pickedSeq = undefined; S.pickedCount = 0;
function pickedIn(p) {
  const first = S.pickedSeq === undefined;
  S.pickedSeq = p.seq;
  if (p.points.length < S.pickedCount) S.pickedCount = 0;  // cleared in the 3D view
  const fresh = p.points.slice(S.pickedCount);
  S.pickedCount = p.points.length;
  if (first || !fresh.length || !permit("preview")) return;
  $("traj-type").value = "waypoints"; $("traj-type").dispatchEvent(new Event("change"));
  setPoints(parsePoints().concat(fresh));
  preview();
}

// ------------------------------------------------------------------------------------------
// parameters

async function loadParams() {
  const res = await api("GET", "/api/params");
  const tb = document.querySelector("#params tbody");
  if (!res.ok) { result("params-result", "warn", reasonsOf(res)); return; }
  tb.innerHTML = "";
  for (const [key, value] of Object.entries(res.data.params)) {
    const m = res.data.meta[key] || {};
    const tr = document.createElement("tr");
    tr.dataset.key = key;
    const range = [m.min != null ? `>= ${m.min}` : "", m.max != null ? `<= ${m.max}` : "",
                   m.choices && m.choices.length ? m.choices.join(" | ") : ""].filter(Boolean).join(", ");
    tr.title = `${m.text || ""}${range ? " (" + range + ")" : ""}`;
    const shown = Array.isArray(value) ? JSON.stringify(value) : String(value);
    tr.innerHTML = `<td>${key.replace(/^performance\./, "perf.")}</td><td><input data-key="${key}" data-cmd="pilot" value='${shown}'></td>` +
                   `<td>${m.unit || ""}</td><td><button data-apply="${key}" data-cmd="pilot">set</button></td>`;
    tb.appendChild(tr);
  }
  applyRole();
}

function parseValue(text) {
  const t = text.trim();
  if (t.startsWith("[")) return JSON.parse(t);
  const x = Number(t);
  return t !== "" && Number.isFinite(x) ? x : t;
}

document.querySelector("#params").addEventListener("click", async (e) => {
  const key = e.target.dataset && e.target.dataset.apply;
  if (!key || !permit("pilot")) return;
  const input = document.querySelector(`input[data-key="${key}"]`);
  let value;
  try { value = parseValue(input.value); } catch (err) { result("params-result", "bad", `${key}: ${err}`); return; }
  const res = await api("POST", "/api/params", { changes: { [key]: value }, by: S.me.user || "browser" });
  const row = input.closest("tr");
  if (res.ok) {
    row.classList.remove("refused");
    result("params-result", "ok", `${key} = ${JSON.stringify(value)}: accepted`);
  } else {
    row.classList.add("refused");
    result("params-result", "bad", `${key} refused, nothing changed:\n${reasonsOf(res)}`);
    const params = res.data && res.data.detail && res.data.detail.params;
    if (params && key in params) input.value = Array.isArray(params[key]) ? JSON.stringify(params[key]) : String(params[key]);
  }
});


// ------------------------------------------------------------------------------------------
// roles and the pilot lease: which command controls this page may use, and why not
//
// Every command control carries data-cmd="<kind>" (index.html, and the parameter rows built
// here); applyRole() enables exactly those this page may use now and says why on the others:
//   estop, preview, camera   every operator and admin (no lease needed)
//   take                     an operator or admin not holding control
//   pilot, release, answer   the one holding control (this page's client id holds the lease)
//   force                    an admin not holding control
//   admin                    admins
// Controls only for looking (log out) carry data-view. A viewer has every command control off.

const COMMANDERS = ["operator", "admin"];

function permit(kind) {
  const role = S.me.role;
  if (!COMMANDERS.includes(role)) return false;
  switch (kind) {
    case "estop": case "preview": case "camera": return true;
    case "take": return !S.holding;
    case "pilot": case "release": case "answer": return S.holding;
    case "force": return role === "admin" && !S.holding;
    case "admin": return role === "admin";
    default: return false;
  }
}

function why(kind) {
  const role = S.me.role;
  if (!COMMANDERS.includes(role)) return `you are logged in as a ${role || "viewer"}: viewers watch only (an admin can make you an operator)`;
  const p = S.pilot;
  switch (kind) {
    case "take": return "you are in control";
    case "force": return role !== "admin" ? "admins only" : "you are in control";
    case "admin": return "admins only";
    default:
      return p ? `${p.user} is in control: ask with Take control` : "nobody is in control: Take control first";
  }
}

function applyRole() {
  for (const el of document.querySelectorAll("[data-cmd]")) {
    const kind = el.dataset.cmd;
    const ok = permit(kind);
    // the circle's centre is computed from the tool when "start at the tool" is ticked
    const formOff = el.hasAttribute("data-center") && $("cc-from-tool").checked;
    el.disabled = !ok || formOff;
    if (!el.dataset.tip) el.dataset.tip = el.title || "";
    el.title = ok ? (formOff ? "computed from the tool's position (untick 'start at the tool' to type it)" : el.dataset.tip)
                  : `${el.dataset.tip ? el.dataset.tip + ": " : ""}not available: ${why(kind)}`;
    el.classList.toggle("locked", !ok);
  }
  const cv = $("panelmap");
  cv.classList.toggle("locked", !permit("preview"));
  cv.title = permit("preview") ? "click: add a waypoint" : `waypoint picking off: ${why("preview")}`;
  $("view3d-card").classList.toggle("locked", !permit("preview"));
  document.body.dataset.role = S.me.role || "";
  document.body.dataset.holding = S.holding ? "yes" : "no";
}
S.permit = permit; S.applyRole = applyRole;

function fmtPilot(p) {
  if (!p) return "nobody";
  return `${p.user}${p.client === S.me.clientId ? " (you)" : ""}`;
}

let pilotKey = null;
function showPilot(p, req) {
  const was = S.holding;
  S.pilot = p;
  S.leaseRequest = req;
  S.holding = !!(p && p.client === S.me.clientId);
  const key = p ? `${p.user}|${p.role}|${p.client}` : "-";
  if (key === pilotKey) { showRequest(req); return; }  // (status frames come ten times a second)
  pilotKey = key;
  $("st-pilot").textContent = fmtPilot(p);
  $("chip-pilot").classList.toggle("up", S.holding);
  $("chip-pilot").classList.toggle("warn", !p);
  const who = $("control-who");
  if (!p) who.textContent = "Nobody is in control.";
  else if (S.holding) who.textContent = `You (${p.user}, ${p.role}) are in control.`;
  else who.textContent = `${p.user} (${p.role}) is in control${p.client && p.user === S.me.user ? " from another page" : ""}.`;
  who.className = `control-who ${S.holding ? "mine" : p ? "other" : "none"}`;
  if (was && !S.holding) {
    const text = p ? `You are no longer in control: ${p.user} is.` : "You are no longer in control (the lease ended): Take control to command again.";
    announce("warn", text);
    result("control-result", "warn", text);
  }
  showRequest(req);
  applyRole();
}

function showRequest(req) {
  // the holder is asked: "op2 asks for control: Give / Keep" (the request lapses on its own)
  const box = $("takeover");
  const mine = S.holding && req && req.client !== S.me.clientId;
  box.classList.toggle("hidden", !mine);
  if (!mine) return;
  $("takeover-text").textContent = `${req.user} asks for control:`;
  const left = req.expires_in_s != null ? Math.max(0, Math.round(req.expires_in_s)) : null;
  $("takeover-left").textContent = left != null ? `(lapses in ${left} s; you keep control if you do not answer)` : "";
}

async function answerRequest(accept) {
  const res = await api("POST", "/api/lease/answer", { accept });
  $("takeover").classList.add("hidden");
  if (!res.ok) { result("control-result", "bad", reasonsOf(res)); return; }
  result("control-result", "ok", accept ? "You gave control away." : "You kept control.");
  if (res.data && "pilot" in res.data) showPilot(res.data.pilot, null);
}
$("takeover-give").addEventListener("click", () => answerRequest(true));
$("takeover-keep").addEventListener("click", () => answerRequest(false));

async function leaseCall(path, okText) {
  const res = await api("POST", path, {});
  if (res.status === 202 || (res.data && res.data.pending)) {
    const lapse = res.data && res.data.lapses_in_s != null ? ` (it lapses after ${Math.round(res.data.lapses_in_s)} s)` : "";
    result("control-result", "warn", `${res.data.text || "asked the pilot"}: waiting for the answer${lapse}`);
  } else if (res.ok) {
    const disarmed = res.data && res.data.disarmed ? ` (disarmed first: ${res.data.disarmed.text || "done"})` : "";
    result("control-result", "ok", okText + disarmed);
    if (res.data && res.data.pilot && res.data.pilot.client === S.me.clientId) S.grantedAt = performance.now();
    if (res.data && "pilot" in res.data) showPilot(res.data.pilot, res.data.request || null);
    else refreshLease();
  } else {
    result("control-result", "bad", reasonsOf(res));
    refreshLease();
  }
  return res;
}
$("take-control").addEventListener("click", () => permit("take") && leaseCall("/api/lease/request", "You are in control."));
$("release-control").addEventListener("click", () => permit("release") && leaseCall("/api/lease/release", "You released control."));
$("force-control").addEventListener("click", () => permit("force") &&
  leaseCall("/api/lease/force", "You took control (forced takeover, audited)."));
S.takeControl = () => leaseCall("/api/lease/request", "You are in control.");

async function refreshLease() {
  const res = await api("GET", "/api/lease");
  if (res.ok && res.data) showPilot(res.data.pilot || null, res.data.request || null);
}

// the holder renews its lease on the telemetry websocket every 0.5 s (over HTTP while it is down)
S.grantedAt = -1e9;
function heartbeat() {
  // (a status frame produced just before a grant may arrive just after it: keep renewing a fresh
  // grant meanwhile; the server ignores a heartbeat of a client that does not hold the lease)
  if (!S.holding && performance.now() - S.grantedAt > 2000) return;
  if (S.ws && S.ws.readyState === WebSocket.OPEN) {
    S.ws.send(JSON.stringify({ type: "heartbeat", client: S.me.clientId }));
    S.heartbeats++;
  } else api("POST", "/api/lease/heartbeat", {});
}
setInterval(heartbeat, 500);

// ------------------------------------------------------------------------------------------
// who is logged in, and logging out

function showMe() {
  $("me-user").textContent = S.me.user;
  $("me-role").textContent = S.me.role;
  $("chip-user").title = `logged in as ${S.me.user} (${S.me.role}) on this page (client ${S.me.clientId})`;
  $("admin").classList.toggle("hidden", S.me.role !== "admin");
  applyRole();
}

$("logout").addEventListener("click", async () => {
  if (S.holding) await api("POST", "/api/lease/release", {});
  await api("POST", "/api/logout", {});
  toLogin();
});

// ------------------------------------------------------------------------------------------
// administration (admins): the audit log and the users

const AUDIT_MAX = 300;
S.auditLast = 0;
S.audit = [];

function auditRow(a) {
  const tr = document.createElement("tr");
  tr.className = `audit ${a.outcome === "accepted" ? "ok" : "bad"}`;
  tr.dataset.id = a.id;
  const cell = (text) => { const td = document.createElement("td"); td.textContent = text ?? ""; tr.appendChild(td); return td; };
  cell((a.wall || "").replace("T", " ").replace(/\.\d+/, "").replace(/\+00:00|Z$/, ""));
  cell(a.who); cell(a.role);
  const what = cell(a.what);
  const change = [a.before != null ? `before: ${JSON.stringify(a.before)}` : "", a.after != null ? `after: ${JSON.stringify(a.after)}` : ""].filter(Boolean).join("\n");
  if (change) what.title = change;
  cell(a.outcome).className = "outcome";
  cell(a.why);
  return tr;
}

async function loadAudit() {
  if (S.me.role !== "admin") return;
  const res = await api("GET", `/api/audit?after=${S.auditLast}&limit=200`);
  if (!res.ok) { result("audit-result", "bad", reasonsOf(res)); return; }
  const entries = (res.data.entries || []).slice().sort((a, b) => a.id - b.id);
  const tb = document.querySelector("#audit tbody");
  for (const a of entries) {
    if (a.id <= S.auditLast) continue;
    S.auditLast = a.id;
    S.audit.push(a);
    tb.prepend(auditRow(a));  // newest first
  }
  while (tb.children.length > AUDIT_MAX) tb.lastChild.remove();
  S.audit.splice(0, Math.max(0, S.audit.length - AUDIT_MAX));
  result("audit-result", "", `${S.audit.length} entries shown (the newest ${AUDIT_MAX} at most); the file keeps every one`);
}

async function loadUsers() {
  if (S.me.role !== "admin") return;
  const res = await api("GET", "/api/users");
  if (!res.ok) { result("users-result", "bad", reasonsOf(res)); return; }
  const list = Array.isArray(res.data) ? res.data : res.data.users || [];
  const tb = document.querySelector("#users tbody");
  tb.innerHTML = "";
  for (const u of list) {
    const name = u.name || u.user || u.username;
    const tr = document.createElement("tr");
    tr.dataset.user = name;
    const opts = ["viewer", "operator", "admin"].map((r) => `<option${r === u.role ? " selected" : ""}>${r}</option>`).join("");
    tr.innerHTML = `<td></td><td><select data-cmd="admin" data-role-of="">${opts}</select></td>` +
                   `<td>${u.must_change ? "one-time" : "set"} <button data-cmd="admin" data-reset="" title="replace the password with a one-time password">reset</button></td>` +
                   `<td><button data-cmd="admin" data-remove="">remove</button></td>`;
    tr.children[0].textContent = name + (name === S.me.user ? " (you)" : "");
    tr.querySelector("select").dataset.roleOf = name;
    tr.querySelector("button[data-remove]").dataset.remove = name;
    tr.querySelector("button[data-reset]").dataset.reset = name;
    tb.appendChild(tr);
  }
  applyRole();
}

document.querySelector("#users").addEventListener("change", async (e) => {
  const name = e.target.dataset && e.target.dataset.roleOf;
  if (!name || !permit("admin")) return;
  const role = e.target.value;
  const res = await api("POST", `/api/users/${encodeURIComponent(name)}`, { role });
  result("users-result", res.ok ? "ok" : "bad", res.ok ? `${name} is now ${role} (their sessions ended: they log in again)` : reasonsOf(res));
  loadUsers(); loadAudit();
});

function showOneTime(text, pw) {
  const el = $("users-result");
  el.className = "result ok";
  el.textContent = text;
  const code = document.createElement("code");
  code.id = "new-password"; code.textContent = pw;
  el.appendChild(code);
}

document.querySelector("#users").addEventListener("click", async (e) => {
  const reset = e.target.dataset && e.target.dataset.reset;
  if (reset && permit("admin")) {
    if (!confirm(`Replace the password of ${reset} with a one-time password? Their sessions end at once.`)) return;
    const res = await api("POST", `/api/users/${encodeURIComponent(reset)}`, { reset_password: true });
    if (res.ok) showOneTime(`${reset}: new one-time password (shown once; they choose their own at the next login): `, res.data.password);
    else result("users-result", "bad", reasonsOf(res));
    loadUsers(); loadAudit();
    return;
  }
  const name = e.target.dataset && e.target.dataset.remove;
  if (!name || !permit("admin")) return;
  if (!confirm(`Remove the user ${name}? Their sessions end at once.`)) return;
  const res = await api("DELETE", `/api/users/${encodeURIComponent(name)}`);
  result("users-result", res.ok ? "ok" : "bad", res.ok ? `${name} removed` : reasonsOf(res));
  loadUsers(); loadAudit();
});

$("user-add").addEventListener("click", async () => {
  if (!permit("admin")) return;
  const name = $("user-name").value.trim(), role = $("user-role").value;
  if (!/^[a-z0-9_.-]{1,32}$/.test(name)) {
    result("users-result", "bad", "user names: 1 to 32 of lower-case letters, digits, _ . -"); return;
  }
  const res = await api("POST", "/api/users", { name, role });
  if (!res.ok) { result("users-result", "bad", reasonsOf(res)); return; }
  showOneTime(`${name} (${role}) added. One-time password (shown once; ${name} chooses a new one at the first login): `,
              res.data.password);
  $("user-name").value = "";
  loadUsers(); loadAudit();
});

// ------------------------------------------------------------------------------------------
// recordings

async function loadRecordings() {
  const res = await api("GET", "/api/recordings");
  if (!res.ok) return;
  const ul = $("recordings");
  ul.innerHTML = "";
  for (const r of res.data.recordings) {
    const li = document.createElement("li");
    const mb = (r.size_bytes / 1e6).toFixed(2);
    const dur = r.duration_s != null ? `${r.duration_s.toFixed(1)} s` : "?";
    li.innerHTML = `<a href="${r.url}" download>${r.name}</a> ${mb} MB, ${dur}${r.active ? " (recording)" : ""}`;
    ul.appendChild(li);
  }
  if (!res.data.recordings.length) ul.innerHTML = "<li class='dim'>none yet</li>";
  $("rec-hint").textContent = "Open with: " + res.data.open_with.join("; or ");
}

// ------------------------------------------------------------------------------------------

async function main() {
  // logged in? (else to the login page); a one-time password is changed there first
  let ses;
  try { ses = await Session.load(); } catch (err) {
    announce("bad", `No answer from the server (${err}): is the console running? Reload to try again.`); return;
  }
  if (ses.status === 401 || (ses.ok && ses.data.must_change_password)) { toLogin(); return; }
  if (!ses.ok) { announce("bad", `session: ${reasonsOf(ses)}`); return; }
  showMe();
  showPilot(null, null);
  refreshLease();
  const res = await api("GET", "/api/description");
  S.desc = res.data;
  $("scenario").textContent = `${S.desc.scenario} (${S.desc.preset})`;
  if (S.desc.panel) { VIEW.cy = S.desc.panel.center_yz_m[0]; VIEW.cz = S.desc.panel.center_yz_m[1]; }
  S.cols = newCols(S.desc);
  buildPlots();
  if (S.desc.viser) $("view3d").src = "/viser/";
  connect();
  loadReference();
  loadParams();
  loadRecordings();
  setInterval(loadRecordings, 5000);
  if (S.me.role === "admin") {
    loadUsers(); loadAudit();
    setInterval(loadAudit, 2000);
  }
  requestAnimationFrame(loop);
}

main();
