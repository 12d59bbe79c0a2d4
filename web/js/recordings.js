// uvms console: the recorded live runs (.rrd), how to open them, and review in the browser.
import { api } from "./api.js";
import { $ } from "./state.js";

export async function loadRecordings() {
  const res = await api("GET", "/api/recordings");
  if (!res.ok) return;
  const ul = $("recordings");
  ul.innerHTML = "";
  const parts = {};  // a long run is written in parts of one recording (server/recorder.py)
  for (const r of res.data.recordings) (parts[r.run] = parts[r.run] || []).push(r);
  for (const r of res.data.recordings) {
    const li = document.createElement("li");
    const mb = (r.size_bytes / 1e6).toFixed(2);
    const dur = r.duration_s != null ? `${r.duration_s.toFixed(1)} s` : "?";
    const all = parts[r.run];
    const part = all.length > 1 ? `, part ${r.part} of ${all.length}` : "";
    li.innerHTML = `<a href="${r.url}" download>${r.name}</a> ${mb} MB, ${dur}${part}${r.active ? " (recording)" : ""} `;
    if (r.review && (r.part === 1 || all.length === 1)) li.appendChild(reviewLink(all));
    ul.appendChild(li);
  }
  if (!res.data.recordings.length) ul.innerHTML = "<li class='dim'>none yet</li>";
  $("rec-hint").textContent = "Open with: " + res.data.open_with.join("; or ");
}

// The Rerun web viewer served by the console itself (/review/, server/review.py), opening every
// part of the run at once: one recording id, so the viewer shows them as one recording.
export function reviewUrl(recs) {
  const q = new URLSearchParams();
  for (const r of recs) q.append("url", location.origin + (r.review || r.url));  // a signed link: the viewer sends no cookie
  return "/review/?" + q.toString();
}

function reviewLink(recs) {
  const a = document.createElement("a");
  a.href = reviewUrl(recs);
  a.target = "_blank";
  a.rel = "noopener";
  a.className = "review";
  a.textContent = recs.length > 1 ? `review (all ${recs.length} parts)` : "review";
  a.title = "Open in the Rerun web viewer, in a new tab (served by this console: nothing to install)";
  return a;
}
