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
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws/telemetry?name=browser";
  const ws = new WebSocket(url);
  S.ws = ws;
  ws.onopen = () => { S.wsUp = true; };
  ws.onclose = () => { S.wsUp = false; setTimeout(connect, 1000); };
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
  $("st-pilot").textContent = st.pilot ? st.pilot.by : "-";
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

async function api(method, path, body) {
  const r = await fetch(path, { method, headers: { "content-type": "application/json" },
                               body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  return { ok: r.ok, status: r.status, data };
}

function reasonsOf(res) {
  const d = res.data && res.data.detail;
  if (d && d.reasons) return d.reasons.join("\n");
  if (typeof d === "string") return d;
  if (Array.isArray(d)) return d.map((x) => `${(x.loc || []).join(".")}: ${x.msg}`).join("\n");
  return `HTTP ${res.status}`;
}

function result(id, kind, text) {
  const el = $(id);
  el.className = `result ${kind}`;
  el.textContent = text;
}

// ------------------------------------------------------------------------------------------
// operations

async function op(name) {
  const res = await api("POST", "/api/ops", { op: name, by: "browser" });
  const a = res.data || {};
  result("ops-result", a.accepted === false ? "bad" : a.accepted ? "ok" : "warn", a.text || reasonsOf(res));
}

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
  btn.addEventListener("pointerdown", (e) => { e.preventDefault(); t0 = e.timeStamp; tick(); });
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
  for (const k of ["waypoints", "line", "sine"]) $(`traj-${k}`).classList.toggle("hidden", $("traj-type").value !== k);
  const p = S.tool ? [S.tool[1], S.tool[2]] : [0, 0];
  if (!$("ln-sy").value) { $("ln-sy").value = p[0].toFixed(4); $("ln-sz").value = p[1].toFixed(4);
    $("ln-ey").value = (p[0] + 0.05).toFixed(4); $("ln-ez").value = p[1].toFixed(4); }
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
  const fromTool = type === "waypoints" || (type === "line" && $("ln-from-tool").checked);
  if (type === "waypoints") path = { type, points_m: parsePoints(), speed_mps: num("wp-speed") };
  else if (type === "line") path = { type, start_m: [num("ln-sy"), num("ln-sz")], end_m: [num("ln-ey"), num("ln-ez")], period_s: num("ln-period") };
  else path = { type, amplitude_m: [num("sn-ay"), num("sn-az")], frequency_radps: [num("sn-wy"), num("sn-wz")] };
  const force = { type: $("f-type").value, value_N: num("f-value"), amplitude_N: num("f-amp"),
                  frequency_radps: num("f-freq"), step_N: num("f-step"), at_s: num("f-at") };
  return { path, force, from_tool: fromTool, by: "browser" };
}

async function preview() {
  const res = await api("POST", "/api/reference/preview", trajBody());
  if (!res.ok) { S.previewPts = null; result("traj-result", "bad", reasonsOf(res)); return null; }
  S.previewPts = res.data.points_m;
  result("traj-result", res.data.feasible ? "ok" : "bad",
         res.data.feasible ? `preview: ${res.data.duration_s.toFixed(1)} s, feasible` : res.data.reasons.join("\n"));
  return res.data;
}

async function sendTraj(body) {
  const res = await api("POST", "/api/reference", body || trajBody());
  if (res.ok && res.data.accepted) {
    result("traj-result", "ok", res.data.text);
    S.previewPts = null;
    loadReference();
  } else result("traj-result", res.ok ? "warn" : "bad", res.ok ? res.data.text : reasonsOf(res));
  return res;
}

$("traj-preview").addEventListener("click", preview);
document.querySelectorAll("[data-cam]").forEach((b) => b.addEventListener("click", () =>
  api("POST", `/api/camera?preset=${b.dataset.cam}`)));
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
  const b = [S.target[0] + d[0], S.target[1] + d[1]];
  sendTraj({ path: { type: "waypoints", points_m: [b], speed_mps: 0.01 }, from_tool: true, by: "browser (jog)" });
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
  if (first || !fresh.length) return;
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
    tr.innerHTML = `<td>${key.replace(/^performance\./, "perf.")}</td><td><input data-key="${key}" value='${shown}'></td>` +
                   `<td>${m.unit || ""}</td><td><button data-apply="${key}">set</button></td>`;
    tb.appendChild(tr);
  }
}

function parseValue(text) {
  const t = text.trim();
  if (t.startsWith("[")) return JSON.parse(t);
  const x = Number(t);
  return t !== "" && Number.isFinite(x) ? x : t;
}

document.querySelector("#params").addEventListener("click", async (e) => {
  const key = e.target.dataset && e.target.dataset.apply;
  if (!key) return;
  const input = document.querySelector(`input[data-key="${key}"]`);
  let value;
  try { value = parseValue(input.value); } catch (err) { result("params-result", "bad", `${key}: ${err}`); return; }
  const res = await api("POST", "/api/params", { changes: { [key]: value }, by: "browser" });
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
  requestAnimationFrame(loop);
}

main();
