// What the runner's pacing figures mean: tooltips on RTF (the sessions table, the Live
// readout) and a Live readout of overruns, slipped ticks and lateness with its own tooltip
// and a help note (the 3D viewer's "What RTF, overruns ... mean" folder says the same).

import { $, fmt, h } from "./ui.js";

export const TIPS = {
  rtf:
    "Real-time factor: sim time / wall time over the last ~2 s; 1.00 is real time. Below ~0.95 the machine " +
    "cannot keep up and the twin runs in slow motion (its physics stays right: every tick is 1 ms of sim time). " +
    "Worry when it stays below 0.9.",
  overruns:
    "Overruns: ticks that finished after their due time (a tick is due 1 ms after the one before). A few per " +
    "second on a busy machine are harmless: the runner catches up by running several ticks in one pass, within " +
    "the max lag (0.1 s by default).",
  slipped:
    "Slipped ticks: ticks given up after the sim fell more than the max lag behind the wall clock; the sim time " +
    "then stays that much behind (nothing is skipped inside the physics). Any at all means the machine was too " +
    "busy: close other programs or sessions, or raise TELESAR_MAX_LAG_S.",
  lateness:
    "Lateness p99: the 99th percentile of how late ticks finished over the last 1000 ticks [ms]. A few ms is " +
    "fine for viewing; it says nothing about the control law, which always sees exactly 1 ms per tick.",
};

/** Put the tooltips and the pacing readout in place (once, at start-up). */
export function initPacing() {
  const rtfHead = [...document.querySelectorAll("#sessions-table th")].find((th) => th.textContent.trim() === "RTF");
  if (rtfHead) rtfHead.title = TIPS.rtf;
  const rtfRead = $("#ro-rtf")?.closest("div");
  if (rtfRead) rtfRead.title = TIPS.rtf;
  const readout = $("#live-readout");
  if (readout && !$("#ro-pacing")) {
    readout.append(
      h("div", { title: `${TIPS.overruns}\n\n${TIPS.slipped}\n\n${TIPS.lateness}` }, h("dt", {}, "pacing"), h("dd", { id: "ro-pacing" }, "—")),
    );
    readout.after(
      h(
        "details",
        { class: "hint pacing-help", id: "pacing-help" },
        h("summary", {}, "What RTF, overruns, slipped ticks and lateness mean"),
        h("ul", {}, Object.values(TIPS).map((t) => h("li", {}, t))),
      ),
    );
  }
}

/** The pacing readout of a state frame (runner figures). */
export function showPacing(frame) {
  const el = $("#ro-pacing");
  if (!el) return;
  const r = frame?.runner;
  if (!r) {
    el.textContent = "—";
    return;
  }
  const late = r.lateness_ms?.p99;
  el.textContent = `${r.overruns ?? 0} overruns · ${r.slipped_ticks ?? 0} slipped · late p99 ${late == null ? "—" : `${fmt(late, 3)} ms`}`;
}
