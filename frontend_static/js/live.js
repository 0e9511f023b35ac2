// The live panel of the selected session: the WebSocket state stream at 20 Hz, a readout,
// uPlot plots of |F_o| vs |F_e| and of the tracking error, the control-law form (law and
// target impedance M/B/K ...), the operator's hand goal, manual stepping and an optional
// embedded 3D view.

import { showExplanations } from "./explain.js";
import { showPacing } from "./pacing.js";
import { ApiError, get, post, put, wsUrl } from "./api.js";
import { linePlot, RollingWindow } from "./plots.js";
import { realtimeFactor, sessionClock, sessionStatus, sessionTime, store, viewerUrl } from "./store.js";
import { $, clearMessage, fmt, h, norm, showError } from "./ui.js";

/** Stream rate [Hz] and plotted time window [s]. */
const STREAM_HZ = 20;
const WINDOW_S = 10;
const RAD2DEG = 180 / Math.PI;
/** Component labels of a 6-vector parameter: translation, then rotation. */
const AXES6 = ["x", "y", "z", "rx", "ry", "rz"];

let ws = null;
let wsSession = null;
let reconnectTimer = null;
let lastFrame = null;
let redrawPending = false;
/** The law and parameters loaded into the control form, and whether the user edited it. */
let formLaw = null;
let formDirty = false;

const forces = new RollingWindow(2, WINDOW_S);
const errors = new RollingWindow(2, WINDOW_S);
let forcePlot = null;
let errorPlot = null;

export function initLive() {
  forcePlot = linePlot($("#plot-forces"), "live:forces", {
    title: "Force presentation",
    xLabel: "t [s]",
    series: [
      { label: "|F_o| [N]", stroke: "#c2410c" },
      { label: "|F_e| [N]", stroke: "#1d4ed8", dash: [6, 3] },
    ],
    scales: { N: { label: "force [N]" } },
  });
  errorPlot = linePlot($("#plot-error"), "live:error", {
    title: "Tracking error X_m − X_s",
    xLabel: "t [s]",
    series: [
      { label: "|e_p| [mm]", stroke: "#009e73", scale: "mm" },
      { label: "|e_r| [deg]", stroke: "#cc79a7", scale: "deg" },
    ],
    scales: { mm: { label: "position [mm]", side: "left" }, deg: { label: "rotation [deg]", side: "right" } },
  });

  store.on("select", onSelect);
  store.on("laws", () => {
    fillControlLaws();
    if (store.selectedId) loadControl(store.selectedId);
  });
  store.on("sessions", syncSessionInfo);

  $("#control-law").addEventListener("change", () => {
    // A different law starts from its own defaults (as the server does on a switch).
    renderParams(store.law($("#control-law").value), null);
    formDirty = true;
  });
  $("#control-params").addEventListener("input", () => (formDirty = true));
  $("#control-form").addEventListener("submit", onApplyControl);
  $("#control-defaults").addEventListener("click", () => {
    renderParams(store.law($("#control-law").value), null);
    formDirty = true;
  });
  $("#operator-form").addEventListener("submit", onSendOperator);
  $("#op-fill").addEventListener("click", fillOperatorFromFrame);
  $("#step-btn").addEventListener("click", onStep);
  $("#live-embed").addEventListener("change", syncEmbed);
}

// -- selection --------------------------------------------------------------------------------

function onSelect(id) {
  closeStream();
  forces.clear();
  errors.clear();
  redraw();
  lastFrame = null;
  formLaw = null;
  formDirty = false;
  setReadout(null);
  $("#live-session").textContent = id ? `— session ${id}` : "— select a session";
  for (const el of ["#control-law", "#control-apply", "#control-defaults", "#op-send", "#op-fill"]) {
    $(el).disabled = !id;
  }
  if (!id) {
    $("#control-params").replaceChildren();
    $("#control-law-desc").textContent = "";
    setConn("idle", "pill-unknown");
  } else {
    openStream(id);
    loadControl(id);
  }
  syncSessionInfo();
  syncEmbed();
}

/** The viewer link and the step button follow the session list (refreshed every second). */
function syncSessionInfo() {
  const s = store.selectedId ? store.session(store.selectedId) : null;
  const link = $("#live-viewer-link");
  const url = s ? viewerUrl(s) : null;
  link.hidden = !url;
  if (url) link.href = url;
  const manual = s ? sessionClock(s) === "manual" : false;
  $("#step-btn").disabled = !manual;
  $("#step-btn").title = manual ? "advance the simulation (manual clock)" : "manual-clock sessions only";
}

function syncEmbed() {
  const box = $("#live-viewer");
  const want = $("#live-embed").checked && store.selectedId;
  const s = want ? store.session(store.selectedId) : null;
  const url = s ? viewerUrl(s) : null;
  if (!url) {
    box.hidden = true;
    box.replaceChildren();
    return;
  }
  const current = box.querySelector("iframe");
  if (current && current.dataset.src === url) return;
  box.replaceChildren(h("iframe", { src: url, title: `3D view of session ${store.selectedId}`, dataset: { src: url } }));
  box.hidden = false;
}

// -- the stream ------------------------------------------------------------------------------

function setConn(text, cls) {
  const el = $("#live-conn");
  el.textContent = `stream: ${text}`;
  el.className = `pill ${cls}`;
}

function openStream(id) {
  wsSession = id;
  const socket = new WebSocket(wsUrl(`api/sessions/${encodeURIComponent(id)}/stream?hz=${STREAM_HZ}`));
  ws = socket;
  setConn("connecting", "pill-unknown");
  socket.addEventListener("open", () => ws === socket && setConn(`${STREAM_HZ} Hz`, "pill-ok"));
  socket.addEventListener("message", (e) => ws === socket && onFrame(e.data));
  socket.addEventListener("close", (e) => {
    if (ws !== socket) return;
    ws = null;
    // Reconnect while the session is still selected and still exists (1 s back-off);
    // 4404 unknown session, 4410 deleted, 1008 bad rate: final.
    const final = [4404, 4410, 1008].includes(e.code);
    if (!final && store.selectedId === id && store.session(id)) {
      setConn(`closed (${e.code}), retrying`, "pill-warn");
      reconnectTimer = setTimeout(() => store.selectedId === id && openStream(id), 1000);
    } else {
      setConn(final ? `closed: ${e.reason || e.code}` : "closed", "pill-unknown");
    }
  });
}

function closeStream() {
  clearTimeout(reconnectTimer);
  if (ws) {
    const socket = ws;
    ws = null;
    socket.close();
  }
  wsSession = null;
}

function onFrame(raw) {
  let msg;
  try {
    msg = JSON.parse(raw);
  } catch {
    return;
  }
  if (msg.type === "error") {
    setConn(`error: ${JSON.stringify(msg.detail)}`, "pill-bad");
    return;
  }
  const frame = msg; // shaped like GET .../state
  lastFrame = frame;
  document.dispatchEvent(new CustomEvent("telesar:frame", { detail: frame })); // network.js
  const t = Number(frame.t);
  if (!Number.isFinite(t)) return;

  const fo = norm(frame.forces?.operator, 0, 3);
  const fe = norm(frame.forces?.environment, 0, 3);
  const e = frame.tracking_error ?? [];
  // A 6-vector error is position [m] then rotation vector [rad]; a shorter one (a single
  // joint-space axis) is an angle [rad].
  const ep = e.length >= 3 ? norm(e, 0, 3) * 1000 : NaN;
  const er = e.length >= 6 ? norm(e, 3, 6) * RAD2DEG : e.length < 3 ? norm(e, 0, e.length) * RAD2DEG : NaN;
  forces.push(t, fo, fe);
  errors.push(t, ep, er);
  setReadout(frame, { fo, fe, ep, er });
  showExplanations(frame); // why the slave does not follow (explain.js)
  showPacing(frame); // overruns, slipped ticks, lateness, with their meaning (pacing.js)
  scheduleRedraw();
  // Start the operator form from the current goal (once, unless the user typed).
  if ($("#op-x").value === "" && document.activeElement?.closest("#operator-form") == null) fillOperatorFromFrame();

  // Follow a law change made elsewhere (another viewer), unless the user is editing.
  if (frame.law && formLaw && frame.law !== formLaw && !formDirty) loadControl(wsSession);
}

function scheduleRedraw() {
  if (redrawPending) return;
  redrawPending = true;
  requestAnimationFrame(() => {
    redrawPending = false;
    redraw();
  });
}

function redraw() {
  forcePlot?.setData(forces.cols);
  errorPlot?.setData(errors.cols);
}

function setReadout(frame, v = {}) {
  const set = (id, text) => ($(id).textContent = text);
  const fault = $("#live-fault");
  if (!frame) {
    for (const id of ["#ro-t", "#ro-status", "#ro-law", "#ro-rtf", "#ro-fo", "#ro-fe", "#ro-ep", "#ro-er"]) set(id, "—");
    fault.hidden = true;
    return;
  }
  set("#ro-t", `${Number(frame.t).toFixed(3)} s`);
  set("#ro-status", sessionStatus(frame) || "—");
  set("#ro-law", frame.law ?? "—");
  const rtf = realtimeFactor(frame);
  if (rtf != null) set("#ro-rtf", fmt(Number(rtf), 3));
  set("#ro-fo", `${fmt(v.fo, 3)} N`);
  set("#ro-fe", `${fmt(v.fe, 3)} N`);
  set("#ro-ep", `${fmt(v.ep, 3)} mm`);
  set("#ro-er", `${fmt(v.er, 3)} deg`);
  fault.hidden = !frame.fault;
  fault.textContent = frame.fault ? `fault: ${frame.fault} — reset the session to clear it` : "";
}

// -- control law form ----------------------------------------------------------------------

function fillControlLaws() {
  const sel = $("#control-law");
  const keep = sel.value;
  sel.replaceChildren(...store.laws.map((l) => h("option", { value: l.name }, `${l.name} — ${l.title ?? ""}`)));
  if (keep) sel.value = keep;
}

async function loadControl(id) {
  if (!id) return;
  try {
    const ctl = await get(`api/sessions/${encodeURIComponent(id)}/control`);
    if (store.selectedId !== id) return;
    formLaw = ctl.law;
    formDirty = false;
    $("#control-law").value = ctl.law;
    renderParams(store.law(ctl.law), ctl.params ?? {});
  } catch (err) {
    showError(err, "control");
  }
}

/** Bounds of entry i of a parameter spec (translation vs rotation for 6-vectors). */
function bounds(spec, i) {
  const rot = spec.size === 6 && i >= 3;
  return {
    min: rot ? spec.min_rotation ?? spec.min : spec.min,
    max: rot ? spec.max_rotation ?? spec.max : spec.max,
    unit: rot ? spec.unit_rotation ?? spec.unit : spec.unit,
  };
}

/**
 * One row per law parameter: a scalar input, or six (x y z | rx ry rz) for a 6-vector,
 * filled with `values` (the session's current parameters) or the law's defaults.
 */
function renderParams(law, values) {
  const box = $("#control-params");
  box.replaceChildren();
  $("#control-law-desc").textContent = law?.description ?? "";
  if (!law) return;
  for (const spec of law.params ?? []) {
    const size = spec.size ?? 1;
    const current = [values?.[spec.name] ?? spec.default].flat();
    const inputs = [];
    for (let i = 0; i < size; i++) {
      const b = bounds(spec, i);
      const axis = size === 6 ? AXES6[i] : "";
      const input = h("input", {
        type: "number",
        id: `param-${spec.name}-${i}`,
        name: size === 1 ? spec.name : `${spec.name}[${i}]`,
        step: "any",
        inputmode: "decimal",
        value: current[i] ?? "",
        min: b.min,
        max: b.max,
        "aria-label": `${spec.name}${size === 1 ? "" : `[${i}] ${axis}`} [${b.unit}]`,
        title: `${spec.description ?? ""} (${b.min} … ${b.max} ${b.unit})`,
        dataset: { param: spec.name, index: i },
      });
      inputs.push(size === 6 ? h("label", {}, axis, input) : h("label", {}, "value", input));
      if (size === 6 && i === 2) inputs.push(h("span", { class: "sep", "aria-hidden": "true" }));
    }
    const units =
      size === 6
        ? `translation [${spec.unit}] · rotation [${spec.unit_rotation ?? spec.unit}]`
        : `[${spec.unit}]`;
    box.append(
      h(
        "div",
        { class: "param", dataset: { param: spec.name } },
        h("span", { class: "param-name", title: spec.description ?? "" }, spec.name),
        h(
          "div",
          { class: "param-body" },
          h("div", { class: "param-unit" }, `${spec.description ?? ""} ${units}`),
          h("div", { class: "param-inputs", role: "group", "aria-label": `${spec.name} ${units}` }, inputs),
        ),
      ),
    );
  }
}

/** The params object of PUT /control from the form: lists, one number per entry. */
function readParams() {
  const params = {};
  for (const input of $("#control-params").querySelectorAll("input[data-param]")) {
    const name = input.dataset.param;
    (params[name] ??= [])[Number(input.dataset.index)] = input.value.trim() === "" ? null : Number(input.value);
  }
  return params;
}

async function onApplyControl(e) {
  e.preventDefault();
  const id = store.selectedId;
  if (!id) return;
  const status = $("#control-status");
  for (const el of $("#control-params").querySelectorAll("input.invalid")) el.classList.remove("invalid");
  status.textContent = "applying…";
  try {
    const out = await put(`api/sessions/${encodeURIComponent(id)}/control`, {
      law: $("#control-law").value,
      params: readParams(),
    });
    status.textContent = `applied ${out?.law ?? ""} (blended in over 0.1 s)`;
    clearMessage("control");
    formLaw = out?.law ?? $("#control-law").value;
    formDirty = false;
    if (out?.params) renderParams(store.law(formLaw), out.params);
  } catch (err) {
    status.textContent = "";
    markInvalid(err);
    showError(err, "control");
  }
}

/** Highlight the input a ParameterError names, e.g. "K[2]: …" or "M: …". */
function markInvalid(err) {
  if (!(err instanceof ApiError)) return;
  const m = /^([A-Za-z_][\w]*)(?:\[(\d)\])?:/.exec(err.message);
  if (!m) return;
  for (const el of $("#control-params").querySelectorAll(`input[data-param="${CSS.escape(m[1])}"]`)) {
    if (m[2] == null || el.dataset.index === m[2]) el.classList.add("invalid");
  }
}

// -- operator goal and stepping ------------------------------------------------------------

/** Fill the goal inputs from the operator's last goal (else the master grip). */
function fillOperatorFromFrame() {
  const op = lastFrame?.operator;
  const p = op?.goal?.position ?? op?.position ?? lastFrame?.master?.wrist?.position;
  if (!p) return;
  ["#op-x", "#op-y", "#op-z"].forEach((sel, i) => ($(sel).value = Number(p[i]).toFixed(3)));
  const sw = op?.goal?.swivel ?? op?.swivel;
  if (sw != null) $("#op-swivel").value = Number(sw).toFixed(3);
}

async function onSendOperator(e) {
  e.preventDefault();
  const id = store.selectedId;
  if (!id) return;
  if ($("#op-x").value === "") fillOperatorFromFrame();
  const status = $("#op-status");
  try {
    // No wxyz: the server keeps the goal orientation.
    await put(`api/sessions/${encodeURIComponent(id)}/operator`, {
      position: ["#op-x", "#op-y", "#op-z"].map((sel) => Number($(sel).value)),
      swivel: Number($("#op-swivel").value || 0),
    });
    status.textContent = "pose sent";
    clearMessage("operator");
  } catch (err) {
    status.textContent = "";
    showError(err, "operator");
  }
}

async function onStep() {
  const id = store.selectedId;
  if (!id) return;
  const status = $("#op-status");
  const seconds = Number($("#step-seconds").value);
  status.textContent = `stepping ${seconds} s…`;
  try {
    const out = await post(`api/sessions/${encodeURIComponent(id)}/step`, { seconds });
    status.textContent = `t = ${fmt(sessionTime(out ?? {}), 4)} s`;
    clearMessage("operator");
  } catch (err) {
    status.textContent = "";
    showError(err, "operator");
  }
}
