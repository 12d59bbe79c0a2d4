// uvms console: live faults (docs/faults.md "Live faults"): inject one into the simulated plant
// now, see those injected in this run, clear them. The form is built from the plant's own fault
// settings (GET /api/faults: per kind its doc and fields, with this robot's thrusters, joints and
// sensor sources); the plant checks the table by a scenario's rules and a refusal names each key
// and rule. Operators and admins (no lease needed: the one who injects faults is often not the one
// who flies); every request is audited. A rig has no simulator: the card says so.
import { api, reasonsOf, result } from "./api.js";
import { applyRole, permit } from "./lease.js";
import { $, S } from "./state.js";

const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);

let form = {};

function fieldHtml(f, source) {
  const id = `fault-f-${f.name}`;
  const tip = esc(f.doc || f.name);
  if (f.type === "choice") {
    const opts = f.choices.map((c) => `<option>${esc(c)}</option>`).join("");
    return `<label title="${tip}">${esc(f.name)} <select id="${id}" data-field="${esc(f.name)}" data-kind="choice" data-cmd="fault">${opts}</select></label>`;
  }
  if (f.type === "array") {
    const n = (f.sizes && f.sizes[source]) || 1;
    const unit = (f.units && f.units[source]) || "";
    return `<label title="${tip}">${esc(f.name)} <input id="${id}" data-field="${esc(f.name)}" data-kind="array" data-cmd="fault" ` +
           `placeholder="${n} number${n > 1 ? "s" : ""}, comma-separated" value="${Array(n).fill(0).join(", ")}"> <span class="dim">${esc(unit)}</span></label>`;
  }
  const dflt = f.default != null ? f.default : "";
  return `<label title="${tip}">${esc(f.name)} <input id="${id}" data-field="${esc(f.name)}" data-kind="number" data-cmd="fault" type="number" step="any" value="${esc(dflt)}"></label>`;
}

function drawFields() {
  const kind = $("fault-kind").value;
  const spec = form[kind];
  const box = $("fault-fields");
  if (!spec) { box.innerHTML = ""; return; }
  const srcSel = box.querySelector('[data-field="source"]');
  const source = srcSel ? srcSel.value : (spec.fields.find((f) => f.name === "source") || { choices: [""] }).choices[0];
  box.innerHTML = `<div class="dim">${esc(spec.doc)}</div>` + spec.fields.map((f) => fieldHtml(f, source)).join("");
  const s = box.querySelector('[data-field="source"]');
  if (s) { s.value = source; s.addEventListener("change", drawFields); }
  applyRole();
}

function table() {
  const out = { kind: $("fault-kind").value };
  for (const el of $("fault-fields").querySelectorAll("[data-field]")) {
    const name = el.dataset.field;
    const text = el.value.trim();
    if (el.dataset.kind === "choice") {
      const x = Number(text);
      out[name] = text !== "" && Number.isInteger(x) ? x : text;  // a joint is a number
    } else if (el.dataset.kind === "array") {
      out[name] = text.split(/[ ,]+/).filter((x) => x !== "").map(Number);
    } else if (text !== "") {
      out[name] = Number(text);
    }
  }
  return out;
}

function showLive(live) {
  const ul = $("faults-live");
  ul.innerHTML = live.length ? live.map((l) => `<li>${esc(l)}</li>`).join("") : '<li class="dim">none injected in this run</li>';
}

let misses = 0;  // refreshes answered "no simulator" in a row (a rig): asked less and less often

export async function loadFaults() {
  const res = await api("GET", "/api/faults");
  if (!res.ok) {
    $("faults-card").classList.add("unavailable");
    result("faults-result", "warn", `${reasonsOf(res)}`);
    misses += 1;
    return false;
  }
  misses = 0;
  $("faults-card").classList.remove("unavailable");
  showLive(res.data.live || []);
  if (Object.keys(form).length) return true;  // built once: a refresh keeps what is being typed
  form = res.data.form || {};
  const sel = $("fault-kind");
  const keep = sel.value;
  sel.innerHTML = Object.keys(form).map((k) => `<option>${esc(k)}</option>`).join("");
  if (keep && form[keep]) sel.value = keep;
  drawFields();
  return true;
}

async function inject() {
  if (!permit("fault")) return;
  const t = table();
  const res = await api("POST", "/api/faults/inject", { fault: t });
  const d = res.ok ? res.data : (res.data && res.data.detail) || {};
  if (d.live) showLive(d.live);
  if (res.ok && t.kind === "controller-restart") {
    result("faults-result", "ok", `controller restart asked at t = ${Number(d.t_plant_s).toFixed(3)} s: the plant goes safe ` +
      "while the controller is down; when the events say it is back, take control, reset and arm");
  } else if (res.ok) result("faults-result", "ok", `${t.kind} injected at t = ${Number(d.t_plant_s).toFixed(3)} s: watch the events and the plots`);
  else result("faults-result", "bad", `${t.kind} refused, nothing injected:\n${reasonsOf(res)}`);
}

async function clear() {
  if (!permit("fault")) return;
  const res = await api("POST", "/api/faults/clear", {});
  const d = res.ok ? res.data : (res.data && res.data.detail) || {};
  if (d.live) showLive(d.live);
  if (res.ok) result("faults-result", "ok", `every live fault ended at t = ${Number(d.t_plant_s).toFixed(3)} s`);
  else result("faults-result", "bad", `clear refused:\n${reasonsOf(res)}`);
}

// the live list: every 5 s, every 60 s while nothing answers (a rig has no simulator)
export function refreshFaults() {
  if (misses < 3 || misses % 12 === 0) loadFaults(); else misses += 1;
}

export function init() {
  $("fault-kind").addEventListener("change", drawFields);
  $("fault-inject").addEventListener("click", inject);
  $("faults-clear").addEventListener("click", clear);
  S.loadFaults = loadFaults;
}
