// uvms console: who is logged in, roles and the pilot lease: which command controls this page may
// use, and why not; taking, giving and keeping control; the lease's heartbeat.
//
// Every command control carries data-cmd="<kind>" (index.html, and the rows the page builds);
// applyRole() enables exactly those this page may use now and says why on the others:
//   estop, preview, camera,  every operator and admin (no lease needed)
//   alarm                    (acknowledge and shelve an alarm)
//   fault                    (inject and clear the simulator's live faults)
//   take                     an operator or admin not holding control
//   pilot, release, answer   the one holding control (this page's client id holds the lease)
//   force                    an admin not holding control
//   admin                    admins
// Controls only for looking (log out) carry data-view. A viewer has every command control off.
import { announce } from "./alarms.js";
import { api, reasonsOf, result, toLogin } from "./api.js";
import { $, S } from "./state.js";

const COMMANDERS = ["operator", "admin"];

export function permit(kind) {
  const role = S.me.role;
  if (!COMMANDERS.includes(role)) return false;
  switch (kind) {
    case "estop": case "preview": case "camera": case "alarm": case "fault": return true;
    case "take": return !S.holding;
    case "pilot": case "release": case "answer": return S.holding;
    case "force": return role === "admin" && !S.holding;
    case "admin": return role === "admin";
    default: return false;
  }
}

export function why(kind) {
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

export function applyRole() {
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
export function showPilot(p, req) {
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
  // the line above tells who is in control now: an older result line must never contradict it
  const said = $("control-result").textContent;
  const saysMine = /^You (are in control|took control|kept control)/.test(said);
  const saysNotMine = /^You (are no longer in control|released control|gave control)/.test(said);
  if ((saysMine && !S.holding) || (saysNotMine && S.holding)) result("control-result", "", "");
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
const IN_CONTROL = "You are in control: this page now commands the robot (ARM is a 1.5 s press).";
S.takeControl = () => leaseCall("/api/lease/request", IN_CONTROL);

export async function refreshLease() {
  const res = await api("GET", "/api/lease");
  if (res.ok && res.data) showPilot(res.data.pilot || null, res.data.request || null);
}

// the holder renews its lease on the telemetry websocket every 0.5 s (over HTTP while it is down)
S.grantedAt = -1e9;
export function heartbeat() {
  // (a status frame produced just before a grant may arrive just after it: keep renewing a fresh
  // grant meanwhile; the server ignores a heartbeat of a client that does not hold the lease)
  if (!S.holding && performance.now() - S.grantedAt > 2000) return;
  if (S.ws && S.ws.readyState === WebSocket.OPEN) {
    S.ws.send(JSON.stringify({ type: "heartbeat", client: S.me.clientId }));
    S.heartbeats++;
  } else api("POST", "/api/lease/heartbeat", {});
}

// who is logged in on this page
export function showMe() {
  $("me-user").textContent = S.me.user;
  $("me-role").textContent = S.me.role;
  $("chip-user").title = `logged in as ${S.me.user} (${S.me.role}) on this page (client ${S.me.clientId})`;
  $("admin").classList.toggle("hidden", S.me.role !== "admin");
  applyRole();
}

export function init() {
  $("takeover-give").addEventListener("click", () => answerRequest(true));
  $("takeover-keep").addEventListener("click", () => answerRequest(false));
  $("take-control").addEventListener("click", () => permit("take") && leaseCall("/api/lease/request", IN_CONTROL));
  $("release-control").addEventListener("click", () => permit("release") && leaseCall("/api/lease/release", "You released control."));
  $("force-control").addEventListener("click", () => permit("force") &&
    leaseCall("/api/lease/force", "You took control (forced takeover, audited)."));
  setInterval(heartbeat, 500);
  $("logout").addEventListener("click", async () => {
    if (S.holding) await api("POST", "/api/lease/release", {});
    await api("POST", "/api/logout", {});
    toLogin();
  });
}
