// uvms console: the recorded live runs (.rrd) and how to open them.
import { api } from "./api.js";
import { $ } from "./state.js";

export async function loadRecordings() {
  const res = await api("GET", "/api/recordings");
  if (!res.ok) return;
  const ul = $("recordings");
  ul.innerHTML = "";
  const parts = {};  // a long run is written in parts of one recording (server/recorder.py)
  for (const r of res.data.recordings) parts[r.run] = (parts[r.run] || 0) + 1;
  for (const r of res.data.recordings) {
    const li = document.createElement("li");
    const mb = (r.size_bytes / 1e6).toFixed(2);
    const dur = r.duration_s != null ? `${r.duration_s.toFixed(1)} s` : "?";
    const part = parts[r.run] > 1 ? `, part ${r.part} of ${parts[r.run]} (open the parts together)` : "";
    li.innerHTML = `<a href="${r.url}" download>${r.name}</a> ${mb} MB, ${dur}${part}${r.active ? " (recording)" : ""}`;
    ul.appendChild(li);
  }
  if (!res.data.recordings.length) ul.innerHTML = "<li class='dim'>none yet</li>";
  $("rec-hint").textContent = "Open with: " + res.data.open_with.join("; or ");
}
