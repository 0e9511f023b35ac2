// The sessions panel: the table (id, scenario, law, clock, status, t, RTF), per-session
// actions (live, 3D view, pause/resume, reset, delete) and the create form.

import { del, post } from "./api.js";
import {
  realtimeFactor,
  sessionClock,
  sessionId,
  sessionScenario,
  sessionStatus,
  sessionTime,
  store,
  viewerUrl,
} from "./store.js";
import { $, clearMessage, fmt, h, showError, showMessage } from "./ui.js";

const REFRESH_MS = 1000;
/** How long a delete button waits for its confirming second click [ms]. */
const CONFIRM_MS = 4000;

let timer = null;
let inflight = null; // the refresh under way: callers await the same one

export function initSessions() {
  store.on("sessions", render);
  store.on("select", () => render(store.sessions));
  store.on("laws", fillLawSelect);

  $("#sessions-refresh").addEventListener("click", () => refresh());
  $("#sessions-auto").addEventListener("change", (e) => (e.target.checked ? startAuto() : stopAuto()));
  $("#create-form").addEventListener("submit", onCreate);
  $("#create-scenario").addEventListener("change", syncEnvironmentOptions);
  $("#create-wall").addEventListener("change", syncEnvironmentOptions);
  syncEnvironmentOptions();
  startAuto();
}

/**
 * Refresh the table; errors are shown once (not every second while the server is down).
 * While a refresh (e.g. the auto-refresh) is in flight, callers get that one: `await
 * refresh()` always returns with the list loaded.
 */
export function refresh() {
  if (inflight) return inflight;
  inflight = (async () => {
    try {
      await store.refreshSessions();
      clearMessage("sessions");
    } catch (err) {
      showError(err, "sessions");
    } finally {
      inflight = null;
    }
  })();
  return inflight;
}

function startAuto() {
  stopAuto();
  timer = setInterval(refresh, REFRESH_MS);
}

function stopAuto() {
  if (timer) clearInterval(timer);
  timer = null;
}

// -- the table -----------------------------------------------------------------------------

function render(sessions) {
  const body = $("#sessions-body");
  // Keep a delete button that is waiting for confirmation across refreshes.
  const confirming = body.querySelector(".btn-danger.confirming")?.dataset.id;
  body.replaceChildren();
  if (!sessions.length) {
    body.append(h("tr", { class: "empty" }, h("td", { colspan: 8 }, "no sessions — create one below")));
    return;
  }
  for (const s of sessions) body.append(row(s, confirming));
}

function row(s, confirming) {
  const id = sessionId(s);
  const status = sessionStatus(s);
  const selected = id === store.selectedId;
  const paused = status === "paused";
  const t = sessionTime(s);
  const rtf = realtimeFactor(s);
  const url = viewerUrl(s);

  const action = (label, fn, extra = {}) =>
    h(
      "button",
      {
        type: "button",
        class: `btn btn-small ${extra.class ?? ""}`,
        "aria-label": `${label} session ${id}`,
        title: extra.title,
        dataset: { action: extra.action ?? label.toLowerCase(), id },
        onclick: (e) => {
          e.stopPropagation();
          fn(e.currentTarget);
        },
      },
      label,
    );

  const delBtn = action("Delete", (btn) => onDelete(id, btn), {
    class: `btn-danger${confirming === id ? " confirming" : ""}`,
    action: "delete",
    title: "click twice to delete",
  });
  if (confirming === id) delBtn.textContent = "Confirm";

  return h(
    "tr",
    {
      class: selected ? "selected" : "",
      dataset: { id },
      "aria-selected": selected ? "true" : "false",
      onclick: () => store.select(id),
    },
    h("td", { class: "mono" }, id),
    h("td", {}, sessionScenario(s), s.axes && s.axes !== "all" ? h("span", { class: "muted" }, ` (${s.axes})`) : null,
      s.default ? h("span", { class: "muted", title: "created at start-up" }, " · default") : null),
    h("td", { class: "mono" }, s.law ?? ""),
    h("td", {}, sessionClock(s)),
    h(
      "td",
      {},
      h("span", { class: `status status-${status}`, title: s.fault ?? "" }, status || "?"),
    ),
    h("td", { class: "num" }, t == null ? "—" : Number(t).toFixed(3)),
    h("td", { class: "num" }, rtf == null ? "—" : fmt(Number(rtf), 3)),
    h(
      "td",
      { class: "actions" },
      action("Live", () => store.select(id), { class: selected ? "active" : "", title: "show in the live panel" }),
      url
        ? h(
            "a",
            {
              class: "btn btn-small",
              href: url,
              target: "_blank",
              rel: "noopener",
              "aria-label": `open the 3D view of session ${id} in a new tab`,
              dataset: { action: "viewer", id },
              onclick: (e) => e.stopPropagation(),
            },
            "3D view ↗",
          )
        : null,
      // Issue 9: the robot's eyes in a cardboard viewer or a desktop browser.
      sessionScenario(s) === "telesar"
        ? h(
            "a",
            {
              class: "btn btn-small",
              href: `hmd/?session=${encodeURIComponent(id)}`,
              target: "_blank",
              rel: "noopener",
              "aria-label": `look through the robot's eyes in session ${id} (HMD page)`,
              dataset: { action: "hmd", id },
              onclick: (e) => e.stopPropagation(),
            },
            "HMD ↗",
          )
        : null,
      paused
        ? action("Resume", () => act(id, "resume"), { action: "resume" })
        : action("Pause", () => act(id, "pause"), { action: "pause" }),
      action("Reset", () => act(id, "reset"), { action: "reset", title: "home pose, t = 0; law and parameters kept" }),
      delBtn,
    ),
  );
}

async function act(id, verb) {
  try {
    await post(`api/sessions/${encodeURIComponent(id)}/${verb}`);
    clearMessage(`session-${id}`);
  } catch (err) {
    showError(err, `session-${id}`);
  }
  refresh();
}

async function onDelete(id, btn) {
  // Two clicks: the first arms the button for CONFIRM_MS.
  if (!btn.classList.contains("confirming")) {
    btn.classList.add("confirming");
    btn.textContent = "Confirm";
    setTimeout(() => {
      const b = document.querySelector(`#sessions-body .btn-danger[data-id="${CSS.escape(id)}"]`);
      if (b) {
        b.classList.remove("confirming");
        b.textContent = "Delete";
      }
    }, CONFIRM_MS);
    return;
  }
  try {
    await del(`api/sessions/${encodeURIComponent(id)}`);
    if (store.selectedId === id) store.select(null);
    showMessage("info", `session ${id} deleted`, { context: `session-${id}` });
  } catch (err) {
    showError(err, `session-${id}`);
  }
  refresh();
}

// -- the create form --------------------------------------------------------------------------

function fillLawSelect(laws) {
  const sel = $("#create-law");
  const keep = sel.value;
  sel.replaceChildren(
    h("option", { value: "" }, "(server default)"),
    ...laws.map((l) => h("option", { value: l.name, title: l.description ?? "" }, `${l.name} — ${l.title ?? ""}`)),
  );
  sel.value = laws.some((l) => l.name === keep) ? keep : "";
}

/** The partner exists only in the telesar scenario, axes only in dual_master; wall_x only
 * matters with a wall. */
function syncEnvironmentOptions() {
  const telesar = $("#create-scenario").value === "telesar";
  $("#create-axes").disabled = telesar;
  const partner = $("#create-partner");
  partner.disabled = !telesar;
  if (!telesar) partner.checked = false;
  $("#create-wall-x").disabled = !$("#create-wall").checked;
}

/** The request body of POST /api/sessions from the form. */
function createBody() {
  const body = {
    scenario: $("#create-scenario").value,
    clock: $("#create-clock").value,
    environment: {
      wall: $("#create-wall").checked,
      forearm_weight: $("#create-weight").checked,
      partner: $("#create-partner").checked,
    },
  };
  const law = $("#create-law").value;
  if (law) body.law = law;
  if (!$("#create-axes").disabled) body.axes = $("#create-axes").value;
  const wx = $("#create-wall-x");
  if (!wx.disabled && wx.value.trim() !== "") {
    // Send what was typed; the server checks the range and names it in its 422.
    body.environment.wall_x = Number(wx.value);
  }
  return body;
}

async function onCreate(e) {
  e.preventDefault();
  const submit = $("#create-submit");
  const status = $("#create-status");
  const wx = $("#create-wall-x");
  wx.classList.remove("invalid");
  submit.disabled = true;
  status.textContent = "creating…";
  try {
    const created = await post("api/sessions", createBody());
    const id = sessionId(created);
    status.textContent = `created ${id}`;
    clearMessage("create");
    await refresh();
    store.select(id);
  } catch (err) {
    status.textContent = "";
    if (/wall_x/.test(err.message)) wx.classList.add("invalid");
    showError(err, "create");
  } finally {
    submit.disabled = false;
  }
}
