// The experiments panel: run the paper's experiments (E1..E6, all) on the server, show our
// metrics beside the paper's numbers, and plot the time series the result carries.
//
// A result is an ExperimentResult (GET /openapi.json; telesar.experiments.result):
// {"experiment", "title", "source", "laws", "metrics", "units", "paper", "paper_notes",
//  "ranking", "protocol", "series"}. With `laws`, metrics are {law: {name: value}} and
// show as one row per metric with an (ours, paper) column pair per law; without, as one
// row per key path (max_overshoot_mm.x). A metric's unit is `units[name]`; the paper's
// value sits at the same key path in `paper`. `series` is {law: {t, units, signals}}:
// one plot per law and pair of units, t [s] on the x axis.

import { api, post } from "./api.js";
import { showFigures } from "./figures.js";
import { destroyPlot, linePlot, PALETTE } from "./plots.js";
import { $, clearMessage, fmt, h, showError } from "./ui.js";

const NAMES = ["E1", "E2", "E3", "E4", "E5", "E6"];
/** How often a running experiment job is polled [ms]. */
const POLL_MS = 500;
const MAX_LINES = 8;
const MAX_POINTS = 20000;

let running = null; // {name, controller, timer}

export function initExperiments() {
  const button = (n, title) =>
    h("button", { type: "button", class: "btn", title, dataset: { experiment: n }, onclick: () => run(n) }, n);
  $("#exp-buttons").replaceChildren(
    ...NAMES.map((n) => button(n, `POST /api/experiments/${n}`)),
    button("all", "E1 to E6, one after another"),
  );
  $("#exp-cancel").addEventListener("click", () => running?.controller.abort());
}

/** Run one experiment, or all of them one after another ("all"), showing each result. */
async function run(name) {
  if (running) return;
  const names = name === "all" ? NAMES : [name];
  const controller = new AbortController();
  const text = $("#exp-progress-text");
  const bar = $("#exp-progress-bar");
  bar.max = names.length;
  bar.removeAttribute("value"); // indeterminate until the first of several is done
  running = { name, controller, timer: null };
  $("#exp-progress").hidden = false;
  setButtons(true);
  try {
    for (const [i, n] of names.entries()) {
      const started = performance.now();
      const label = names.length > 1 ? `${n} (${i + 1}/${names.length})` : n;
      const tick = () =>
        (text.textContent =
          `${label} running on the server … ${((performance.now() - started) / 1000).toFixed(1)} s ` +
          "(headless and deterministic; one experiment takes up to a minute)");
      tick();
      clearInterval(running.timer);
      running.timer = setInterval(tick, 200);
      try {
        const result = await runJob(n, controller.signal);
        showResult({ experiment: n, ...result }, (performance.now() - started) / 1000);
        clearMessage(`experiment-${n}`);
        if (names.length > 1) bar.value = i + 1;
      } catch (err) {
        if (err.name === "AbortError") break;
        showError(err, `experiment-${n}`); // and go on with the next one
      }
    }
  } finally {
    clearInterval(running.timer);
    running = null;
    $("#exp-progress").hidden = true;
    setButtons(false);
  }
}

/** POST starts a job (202); poll it until done and return its result. Cancel = DELETE it. */
async function runJob(name, signal) {
  const job = await post(`api/experiments/${encodeURIComponent(name)}`, {}, { signal });
  const path = String(job.url).replace(/^\//, "");
  const cancel = () => api("DELETE", path).catch(() => {});
  signal.addEventListener("abort", cancel, { once: true });
  try {
    for (;;) {
      const polled = await api("GET", path, undefined, { signal });
      if (polled.status === "done") return polled.result;
      if (polled.status === "failed") throw new Error(`${name} failed on the server: ${polled.error}`);
      if (polled.status === "cancelled") throw new DOMException("cancelled", "AbortError");
      await new Promise((resolve, reject) => {
        const timer = setTimeout(resolve, POLL_MS);
        signal.addEventListener("abort", () => { clearTimeout(timer); reject(new DOMException("cancelled", "AbortError")); }, { once: true });
      });
    }
  } finally {
    signal.removeEventListener("abort", cancel);
  }
}

function setButtons(busy) {
  for (const b of $("#exp-buttons").querySelectorAll("button")) {
    b.disabled = busy;
    b.classList.toggle("active", busy && b.dataset.experiment === running?.name);
  }
  $("#experiments-panel").setAttribute("aria-busy", busy ? "true" : "false");
}

// -- a result card ----------------------------------------------------------------------------

function showResult(result, seconds) {
  const name = String(result.experiment ?? "?");
  const results = $("#exp-results");
  results.querySelector(":scope > p.muted")?.remove();
  const old = results.querySelector(`.exp-card[data-experiment="${CSS.escape(name)}"]`);
  old?.querySelectorAll("[data-plot]").forEach((el) => destroyPlot(el.dataset.plot));

  const plots = seriesPlots(result, name);
  const json = new Blob([JSON.stringify(result, null, 2)], { type: "application/json" });
  const card = h(
    "article",
    { class: "exp-card", dataset: { experiment: name }, "aria-label": `results of experiment ${name}` },
    h(
      "header",
      {},
      h(
        "h3",
        {},
        name,
        result.title ? ` — ${result.title}` : "",
        result.source ? h("span", { class: "muted" }, ` · paper: ${result.source}`) : null,
      ),
      h(
        "span",
        { class: "hint" },
        `answered in ${seconds.toFixed(1)} s · `,
        h("a", { href: URL.createObjectURL(json), download: `telesar-${name}.json` }, "result JSON"),
      ),
    ),
    h(
      "div",
      { class: `exp-body${plots.length ? "" : " no-plots"}` },
      h("div", {}, h("div", { class: "exp-tables" }, metricsTable(result), rankingTable(result)), notes(result)),
      plots.length ? h("div", { class: "exp-plots" }) : null,
    ),
  );
  if (old) old.replaceWith(card);
  else results.prepend(card);

  // Plots after the card is in the DOM, so they take its width.
  const box = card.querySelector(".exp-plots");
  plots.forEach((g, i) => {
    const key = `exp:${name}:${i}`;
    const el = h("div", { class: "plot", dataset: { plot: key } });
    box.append(h("figure", { class: "plot-figure" }, el, h("figcaption", {}, g.caption)));
    linePlot(el, key, { title: g.title, xLabel: g.xLabel, series: g.series, scales: g.scales, height: 190, data: g.data });
  });
  showFigures(card, name); // the paper's figures, drawn by the server (figures.js)
}

/** The protocol (the scripted operator motion, the metric definitions). */
function notes(result) {
  if (!result.protocol) return null;
  return h("dl", { class: "notes" }, h("dt", {}, "protocol"), h("dd", {}, String(result.protocol)));
}

// -- metrics beside the paper ------------------------------------------------------------------

const isObject = (v) => v != null && typeof v === "object" && !Array.isArray(v);
const show = (v) => (typeof v === "number" ? fmt(v, 4) : v == null ? "—" : String(v));
const ratio = (a, b) => (typeof a === "number" && typeof b === "number" && b !== 0 ? fmt(a / b, 3) : "");
/** The value at a key path ("max_overshoot_mm.x") of a nested object. */
const at = (obj, path) => path.split(".").reduce((o, k) => (isObject(o) ? o[k] : undefined), obj);

/** Key paths of the leaves of a metrics object: "name" or "name.axis". */
function leaves(obj, prefix = "") {
  return Object.entries(isObject(obj) ? obj : {}).flatMap(([k, v]) =>
    isObject(v) ? leaves(v, `${prefix}${k}.`) : [`${prefix}${k}`],
  );
}

function metricsTable(result) {
  const laws = Array.isArray(result.laws) ? result.laws : [];
  return laws.length ? lawTable(result, laws) : flatTable(result);
}

/** One row per metric; an (ours, paper) column pair per law; the paper's notes per law. */
function lawTable(result, laws) {
  const metrics = isObject(result.metrics) ? result.metrics : {};
  const paper = isObject(result.paper) ? result.paper : {};
  const units = isObject(result.units) ? result.units : {};
  const notesByLaw = isObject(result.paper_notes) ? result.paper_notes : {};
  const names = [...new Set(laws.flatMap((law) => leaves(metrics[law])))];
  const head = h(
    "thead",
    {},
    h(
      "tr",
      {},
      h("th", { scope: "col", rowspan: 2 }, "metric"),
      h("th", { scope: "col", rowspan: 2 }, "unit"),
      laws.map((law) => h("th", { scope: "colgroup", colspan: 2, class: "group mono" }, law)),
    ),
    h("tr", {}, laws.flatMap(() => [h("th", { scope: "col", class: "num group-start" }, "ours"), h("th", { scope: "col", class: "num" }, "paper")])),
  );
  const rows = names.map((n) =>
    h(
      "tr",
      { dataset: { metric: n } },
      h("th", { scope: "row", class: "mono" }, n),
      h("td", {}, units[n.split(".")[0]] ?? ""),
      laws.flatMap((law) => [
        h("td", { class: "num ours group-start" }, show(at(metrics[law], n))),
        h("td", { class: "num paper" }, show(at(paper[law], n))),
      ]),
    ),
  );
  if (laws.some((law) => notesByLaw[law])) {
    rows.push(
      h(
        "tr",
        { class: "paper-notes" },
        h("th", { scope: "row" }, "paper says"),
        h("td", {}),
        laws.map((law) => h("td", { colspan: 2, class: "paper group-start" }, notesByLaw[law] ?? "")),
      ),
    );
  }
  return h(
    "table",
    { class: "data metrics" },
    h("caption", { class: "sr-only" }, `${result.experiment}: our metrics beside the paper's, per law`),
    head,
    h("tbody", {}, rows),
  );
}

/** One row per key path: metric, unit, ours, paper, ours / paper. */
function flatTable(result) {
  const metrics = isObject(result.metrics) ? result.metrics : {};
  const units = isObject(result.units) ? result.units : {};
  const rows = leaves(metrics).map((path) => {
    const v = at(metrics, path);
    const p = at(result.paper, path);
    return h(
      "tr",
      { dataset: { metric: path } },
      h("th", { scope: "row", class: "mono" }, path),
      h("td", {}, units[path.split(".")[0]] ?? ""),
      h("td", { class: "num ours" }, show(v)),
      h("td", { class: "num paper" }, show(p)),
      h("td", { class: "num" }, ratio(v, p)),
    );
  });
  return h(
    "table",
    { class: "data metrics" },
    h("caption", { class: "sr-only" }, `${result.experiment}: ours beside the paper's`),
    h("thead", {}, h("tr", {}, ["metric", "unit", "ours", "paper", "ours / paper"].map((c, i) => h("th", { scope: "col", class: i >= 2 ? "num" : "" }, c)))),
    h("tbody", {}, rows.length ? rows : h("tr", { class: "empty" }, h("td", { colspan: 5 }, "no metrics in the result"))),
  );
}

/** Which law is best or worst at what, ours beside the paper's. */
function rankingTable(result) {
  const ranking = isObject(result.ranking) ? Object.entries(result.ranking) : [];
  if (!ranking.length) return null;
  const paper = isObject(result.paper?.ranking) ? result.paper.ranking : {};
  return h(
    "table",
    { class: "data metrics" },
    h("caption", { class: "sr-only" }, `${result.experiment}: ranking of the laws, ours beside the paper's`),
    h("thead", {}, h("tr", {}, ["ranking", "ours", "paper"].map((c) => h("th", { scope: "col" }, c)))),
    h(
      "tbody",
      {},
      ranking.map(([k, v]) =>
        h("tr", { dataset: { metric: `ranking.${k}` } }, h("th", { scope: "row", class: "mono" }, k), h("td", { class: "ours" }, String(v)), h("td", { class: "paper" }, show(paper[k]))),
      ),
    ),
  );
}

// -- time series ----------------------------------------------------------------------------

/**
 * Stroke and dash of a line: F_o orange and F_e blue (as in the live plot), components
 * dashed; master_x / slave_x pairs share a colour per axis, the slave dashed.
 */
function style(label, i, labels) {
  const f = /^F_([oe])(.*)$/.exec(label);
  if (f) return { stroke: f[1] === "o" ? "#d55e00" : "#0072b2", dash: /^_[xyz]/.test(f[2]) ? [5, 3] : undefined };
  const ms = /^(master|slave)_(.+)$/.exec(label);
  if (ms) {
    const axes = [...new Set(labels.map((l) => /^(?:master|slave)_(.+)$/.exec(l)?.[1]).filter(Boolean))];
    return { stroke: PALETTE[axes.indexOf(ms[2]) % PALETTE.length], dash: ms[1] === "slave" ? [5, 3] : undefined };
  }
  return { stroke: PALETTE[i % PALETTE.length] };
}

/** Plots of `result.series`: per law, its signals against t, one y scale per unit (two
 * units a plot at most). */
function seriesPlots(result, name) {
  const out = [];
  for (const [law, s] of Object.entries(isObject(result.series) ? result.series : {})) {
    if (!isObject(s) || !Array.isArray(s.t) || !isObject(s.signals)) continue;
    const units = isObject(s.units) ? s.units : {};
    const stride = Math.ceil(s.t.length / MAX_POINTS);
    const thin = (a) => (stride > 1 ? a.filter((_, i) => i % stride === 0) : a);
    const byUnit = new Map();
    for (const label of Object.keys(s.signals).slice(0, MAX_LINES)) {
      const u = units[label] ?? "";
      byUnit.set(u, [...(byUnit.get(u) ?? []), label]);
    }
    const unitList = [...byUnit.keys()];
    for (let k = 0; k < unitList.length; k += 2) {
      const pair = unitList.slice(k, k + 2);
      const labels = pair.flatMap((u) => byUnit.get(u));
      out.push({
        title: `${name} · ${law}`,
        caption: `${labels.join(", ")} vs t [s]${stride > 1 ? ` (every ${stride}th point)` : ""}`,
        xLabel: "t [s]",
        scales: Object.fromEntries(pair.map((u, j) => [`u${j}`, { label: u ? `[${u}]` : "", side: j ? "right" : "left" }])),
        series: labels.map((l, i) => ({ label: `${l} [${units[l] ?? ""}]`, scale: `u${pair.indexOf(units[l] ?? "")}`, ...style(l, i, labels) })),
        data: [thin(s.t), ...labels.map((l) => thin(s.signals[l]))],
      });
    }
  }
  return out;
}
