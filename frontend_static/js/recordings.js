// The recordings panel: start/stop the selected session's recording, and the list of
// recordings (GET api/recordings: id, session, law, status, duration, size) with download,
// play (a new realtime session re-enacts it; its 3D view opens in a new tab) and delete.

import { del, get, post } from "./api.js";
import { refresh as refreshSessions } from "./sessions.js";
import { sessionId, store } from "./store.js";
import { $, clearMessage, fmt, h, showError, showMessage } from "./ui.js";

const REFRESH_MS = 2000;
let list = [];
let loading = null;
let confirming = null; // id of the recording whose Delete waits for its second click

function confirmButton(button, id) {
  if (confirming === id) {
    button.classList.add("confirming");
    button.textContent = "Confirm";
  }
  return button;
}

export function initRecordings() {
  $("#rec-start").addEventListener("click", () => action("start"));
  $("#rec-stop").addEventListener("click", () => action("stop"));
  $("#rec-refresh").addEventListener("click", () => refresh());
  store.on("select", syncButtons);
  store.on("sessions", syncButtons);
  refresh();
  setInterval(() => document.visibilityState === "visible" && refresh(), REFRESH_MS);
}

/** The recording in progress of the selected session, if any. */
function recordingOf(id) {
  return list.find((r) => r.session === id && r.state === "recording") ?? null;
}

function syncButtons() {
  const id = store.selectedId;
  $("#rec-session").textContent = `session: ${id ?? "— (select one above)"}`;
  const active = id ? recordingOf(id) : null;
  $("#rec-start").disabled = !id || !!active;
  $("#rec-stop").disabled = !active;
}

/** Reload the list (one request at a time; callers share the one in flight). */
export function refresh() {
  if (loading) return loading;
  loading = (async () => {
    try {
      list = (await get("api/recordings")) ?? [];
      render();
      clearMessage("recordings");
    } catch (err) {
      showError(err, "recordings");
    } finally {
      loading = null;
    }
  })();
  return loading;
}

async function action(kind) {
  const id = store.selectedId;
  if (!id) return;
  try {
    const rec = await post(`api/sessions/${encodeURIComponent(id)}/recording`, { action: kind });
    clearMessage("recordings-action");
    showMessage("info", kind === "start" ? `recording ${rec.id} started` : `recording ${rec.id} stopped`, { context: "recordings-info" });
  } catch (err) {
    // Its own context: the list's refresh below clears "recordings" (the list's errors), and
    // a refusal (409: another client holds the control lock) must stay on screen.
    showError(err, "recordings-action");
  }
  await refresh();
}

const size = (b) => (b >= 1e6 ? `${fmt(b / 1e6, 3)} MB` : `${fmt(b / 1e3, 3)} kB`);

function render() {
  const body = $("#rec-body");
  body.replaceChildren();
  if (!list.length) body.append(h("tr", { class: "empty" }, h("td", { colspan: 7 }, "no recordings yet")));
  for (const r of [...list].reverse()) body.append(row(r));
  syncButtons();
}

function row(r) {
  const btn = (label, fn, extra = {}) =>
    h("button", { type: "button", class: `btn btn-small ${extra.class ?? ""}`, title: extra.title, dataset: { action: label.toLowerCase(), id: r.id }, onclick: fn }, label);
  const status = h("span", { class: `rec-state rec-${r.state}` }, r.state);
  return h(
    "tr",
    { dataset: { id: r.id, state: r.state } },
    h("td", { class: "mono" }, r.id),
    h("td", { class: "mono" }, r.session),
    h("td", { class: "mono" }, r.law ?? "—"),
    h("td", {}, status, r.note ? h("div", { class: "hint" }, r.note) : null),
    h("td", { class: "num" }, r.seconds == null ? "—" : `${fmt(r.seconds, 4)} s`),
    h("td", { class: "num" }, size(r.bytes ?? 0)),
    h(
      "td",
      { class: "actions" },
      h("a", { class: "btn btn-small", href: r.url.replace(/^\//, ""), download: `${r.id}.mcap`, dataset: { action: "download", id: r.id } }, "Download"),
      btn("Play", () => play(r), { title: "a new realtime session re-enacts the recording; its 3D view opens" }),
      confirmButton(btn("Delete", (e) => remove(r, e.currentTarget), { class: "btn-danger", title: "click twice to delete" }), r.id),
    ),
  );
}

async function play(r) {
  // Open the tab now (inside the click, so no popup blocker), point it at the viewer after.
  const tab = window.open("about:blank", "_blank");
  try {
    const info = await post(`api/recordings/${encodeURIComponent(r.id)}/play`, {});
    const url = new URL(info.viewer_url.replace(/^\//, ""), document.baseURI).href;
    if (tab) tab.location.href = url;
    showMessage("info", `playing ${r.id} in session ${sessionId(info)} (3D view: ${info.viewer_url})`, { context: "recordings-info" });
    await refreshSessions();
    store.select(sessionId(info));
  } catch (err) {
    tab?.close();
    showError(err, "recordings");
  }
}

async function remove(r, button) {
  // The first click asks for a second one within 4 s; kept across list refreshes.
  if (confirming !== r.id) {
    confirming = r.id;
    button.classList.add("confirming");
    button.textContent = "Confirm";
    setTimeout(() => {
      if (confirming === r.id) confirming = null;
      render();
    }, 4000);
    return;
  }
  confirming = null;
  try {
    await del(`api/recordings/${encodeURIComponent(r.id)}`);
  } catch (err) {
    showError(err, "recordings");
  }
  await refresh();
}
