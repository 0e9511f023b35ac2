// The experiments panel: run the paper's experiments (E1..E5, all) on the server, show our
// metrics beside the paper's numbers, and plot the time series the result carries.
//
// A result is {"experiment": NAME, "metrics": {...}, "paper": {...}, "protocol": "...",
// "series": {...}}. Metrics shaped {group: {metric: value}} (one group per law) become one
// row per metric with an (ours, paper) column pair per group. A paper value belongs to a
// metric when its key path names the same group and its last key is the metric's name or a
// prefix of it (paper.table_6.impedance.following ~ metrics.impedance.following_rms_error).
// Other result keys the paper also has (e.g. `ranking`) are compared in a second table.
// Any object holding numeric arrays (e.g. series.impedance = {t: [...], F_o_N: [...]})
// becomes a uPlot plot; an array called t/time is the x axis [s].

import { post } from "./api.js";
import { showFigures } from "./figures.js";
import { destroyPlot, linePlot, PALETTE } from "./plots.js";
import { $, clearMessage, fmt, h, showError } from "./ui.js";

const NAMES = ["E1", "E2", "E3", "E4", "E5"];
/** Arrays at least this long are time series (plotted); shorter ones are table values. */
const MIN_SERIES = 8;
const MAX_LINES = 8;
const MAX_POINTS = 20000;
const X_KEYS = ["t", "time", "t_s", "time_s"];
/** Result keys shown elsewhere (not as notes or comparisons). */
const STRUCTURAL = new Set(["experiment", "title", "description", "metrics", "paper", "series", "units"]);
/** Paper keys that cite where the numbers come from ("Fig. 20"), shown in the card header. */
const SOURCE_KEYS = ["figure", "table", "source"];

let running = null; // {name, controller, timer}

export function initExperiments() {
  const button = (n, title) =>
    h("button", { type: "button", class: "btn", title, dataset: { experiment: n }, onclick: () => run(n) }, n);
  $("#exp-buttons").replaceChildren(
    ...NAMES.map((n) => button(n, `POST /api/experiments/${n}`)),
    button("all", "E1 to E5, one after another"),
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
        const result = await post(`api/experiments/${encodeURIComponent(n)}`, {}, { signal: controller.signal });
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

  const paper = isObject(result.paper) ? result.paper : {};
  const source = SOURCE_KEYS.map((k) => paper[k]).filter((v) => typeof v === "string");
  const groups = findSeries(result, name);
  const json = new Blob([JSON.stringify(result, null, 2)], { type: "application/json" });
  const card = h(
    "article",
    { class: "exp-card", dataset: { experiment: name }, "aria-label": `results of experiment ${name}` },
    h(
      "header",
      {},
      h("h3", {}, name, result.title ? ` — ${result.title}` : "", source.length ? h("span", { class: "muted" }, ` · paper: ${source.join(", ")}`) : null),
      h(
        "span",
        { class: "hint" },
        `answered in ${seconds.toFixed(1)} s · `,
        h("a", { href: URL.createObjectURL(json), download: `telesar-${name}.json` }, "result JSON"),
      ),
    ),
    result.description ? h("p", { class: "hint" }, String(result.description)) : null,
    h(
      "div",
      { class: `exp-body${groups.length ? "" : " no-plots"}` },
      h("div", {}, comparisonTables(result), notes(result)),
      groups.length ? h("div", { class: "exp-plots" }) : null,
    ),
  );
  if (old) old.replaceWith(card);
  else results.prepend(card);

  // Plots after the card is in the DOM, so they take its width.
  const plots = card.querySelector(".exp-plots");
  groups.forEach((g, i) => {
    const key = `exp:${name}:${i}`;
    const el = h("div", { class: "plot", dataset: { plot: key } });
    plots.append(h("figure", { class: "plot-figure" }, el, h("figcaption", {}, g.caption)));
    linePlot(el, key, { title: g.title, xLabel: g.xLabel, series: g.series, scales: g.scales, height: 190, data: g.data });
  });
  showFigures(card, name); // the paper's figures, drawn by the server (figures.js)
}

/** Free-text fields of a result (the scripted operator motion, notes, ...). */
function notes(result) {
  const paper = isObject(result.paper) ? result.paper : {};
  const items = Object.entries(result).filter(
    ([k, v]) => !STRUCTURAL.has(k) && !(k in paper) && (typeof v === "string" || typeof v === "number"),
  );
  if (!items.length) return null;
  return h("dl", { class: "notes" }, items.flatMap(([k, v]) => [h("dt", {}, k), h("dd", {}, String(v))]));
}

// -- metrics beside the paper ------------------------------------------------------------------

const isObject = (v) => v != null && typeof v === "object" && !Array.isArray(v);
const isNumArray = (v) => Array.isArray(v) && v.length > 0 && v.every((x) => typeof x === "number" || x === null);
const isScalar = (v) => !isObject(v) && !(Array.isArray(v) && v.length >= MIN_SERIES);

/** Flatten to Map("a.b.c" -> scalar | short array); long arrays (series) are skipped. */
function flatten(obj, prefix = [], out = new Map()) {
  if (!isObject(obj)) return out;
  for (const [k, v] of Object.entries(obj)) {
    const path = [...prefix, k];
    if (isObject(v)) flatten(v, path, out);
    else if (isScalar(v)) out.set(path.join("."), v);
  }
  return out;
}

const UNIT_SUFFIX = [
  [/_Nm$/, "N m"], [/_N$/, "N"], [/_mm$/, "mm"], [/_m$/, "m"], [/_ms$/, "ms"], [/_s$/, "s"],
  [/_rad$/, "rad"], [/_deg$/, "deg"], [/_kg$/, "kg"], [/_Hz$/i, "Hz"], [/_mps$/, "m/s"],
];

/** The unit of a key path from its suffix (max_overshoot_mm.x -> mm, peak_N -> N). */
function unitOf(path, units) {
  const parts = path.split(".");
  const given = units?.[path] ?? units?.[parts[parts.length - 1]];
  if (given) return given;
  for (let i = parts.length - 1; i >= 0; i--) {
    for (const [re, u] of UNIT_SUFFIX) if (re.test(parts[i])) return u;
  }
  return "";
}

const show = (v) =>
  Array.isArray(v) ? `[${v.map((x) => fmt(x, 4)).join(", ")}]` : typeof v === "number" ? fmt(v, 4) : v == null ? "—" : String(v);
const ratio = (a, b) => (typeof a === "number" && typeof b === "number" && b !== 0 ? fmt(a / b, 3) : "");

/** Paper values by key path, with lookup that records what was used. */
class PaperIndex {
  constructor(paper) {
    this.values = flatten(paper);
    for (const k of SOURCE_KEYS) this.values.delete(k);
    this.used = new Set();
  }

  take(path) {
    this.used.add(path);
    return this.values.get(path);
  }

  /** The paper's value of `metric` (a key path), exact or by the group/prefix rule. */
  find(metric) {
    if (this.values.has(metric)) return this.take(metric);
    const parts = metric.split(".");
    const last = parts[parts.length - 1];
    const context = parts.slice(0, -1);
    for (const path of this.values.keys()) {
      const p = path.split(".");
      const key = p[p.length - 1];
      const prefix = key === last || (last.startsWith(key) && last[key.length] === "_");
      if (prefix && context.every((c) => p.slice(0, -1).includes(c))) return this.take(path);
    }
    return undefined;
  }

  /** A paper value that describes a whole group (e.g. paper.impedance = "stable trace"). */
  about(group) {
    return typeof this.values.get(group) === "string" ? this.take(group) : undefined;
  }

  rest() {
    return [...this.values].filter(([path]) => !this.used.has(path));
  }
}

/** The metrics table, then comparisons of other keys (e.g. ranking), then paper leftovers. */
function comparisonTables(result) {
  const paper = new PaperIndex(isObject(result.paper) ? result.paper : {});
  const metrics = isObject(result.metrics) ? result.metrics : {};
  const groups = Object.entries(metrics);
  const pivot = groups.length >= 2 && groups.every(([, v]) => isObject(v) && Object.values(v).every((x) => !isObject(x)));
  const out = [pivot ? pivotTable(result, groups, paper) : flatTable(result.experiment, flatten(metrics), paper, result.units)];

  // Result keys the paper also reports (e.g. which law is best at what).
  for (const key of Object.keys(isObject(result.paper) ? result.paper : {})) {
    if (STRUCTURAL.has(key) || !(key in result)) continue;
    const ours = flatten({ [key]: result[key] });
    if (ours.size) out.push(flatTable(`${result.experiment} ${key}`, ours, paper, result.units, key));
  }

  const rest = paper.rest();
  if (rest.length) {
    out.push(
      h(
        "table",
        { class: "data paper-only" },
        h("caption", {}, "paper values without a matching metric"),
        h("tbody", {}, rest.map(([path, v]) => h("tr", {}, h("th", { scope: "row", class: "mono" }, path), h("td", { class: "num paper" }, show(v))))),
      ),
    );
  }
  return h("div", { class: "exp-tables" }, out);
}

/** One row per metric; an (ours, paper) column pair per group (law). */
function pivotTable(result, groups, paper) {
  const names = [...new Set(groups.flatMap(([, v]) => Object.keys(v).filter((n) => isScalar(v[n]))))];
  const about = groups.map(([g]) => paper.about(g));
  const head = h(
    "thead",
    {},
    h(
      "tr",
      {},
      h("th", { scope: "col", rowspan: 2 }, "metric"),
      h("th", { scope: "col", rowspan: 2 }, "unit"),
      groups.map(([g]) => h("th", { scope: "colgroup", colspan: 2, class: "group mono" }, g)),
    ),
    h("tr", {}, groups.flatMap(() => [h("th", { scope: "col", class: "num group-start" }, "ours"), h("th", { scope: "col", class: "num" }, "paper")])),
  );
  const rows = names.map((n) =>
    h(
      "tr",
      { dataset: { metric: n } },
      h("th", { scope: "row", class: "mono" }, n),
      h("td", {}, unitOf(n, result.units)),
      groups.flatMap(([g, v]) => [
        h("td", { class: "num ours group-start" }, show(v[n])),
        h("td", { class: "num paper" }, show(paper.find(`${g}.${n}`))),
      ]),
    ),
  );
  if (about.some((a) => a !== undefined)) {
    rows.push(
      h(
        "tr",
        { class: "paper-notes" },
        h("th", { scope: "row" }, "paper says"),
        h("td", {}),
        about.map((a) => h("td", { colspan: 2, class: "paper group-start" }, a ?? "")),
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
function flatTable(caption, values, paper, units, heading = "metric") {
  const rows = [...values].map(([path, v]) => {
    const p = paper.find(path);
    return h(
      "tr",
      { dataset: { metric: path } },
      h("th", { scope: "row", class: "mono" }, path),
      h("td", {}, unitOf(path, units)),
      h("td", { class: "num ours" }, show(v)),
      h("td", { class: "num paper" }, show(p)),
      h("td", { class: "num" }, ratio(v, p)),
    );
  });
  return h(
    "table",
    { class: "data metrics" },
    h("caption", { class: "sr-only" }, `${caption}: ours beside the paper's`),
    h("thead", {}, h("tr", {}, [heading, "unit", "ours", "paper", "ours / paper"].map((c, i) => h("th", { scope: "col", class: i >= 2 ? "num" : "" }, c)))),
    h("tbody", {}, rows.length ? rows : h("tr", { class: "empty" }, h("td", { colspan: 5 }, "no metrics in the result"))),
  );
}

// -- time series ----------------------------------------------------------------------------

/** Columns of an array of rows ([[fx, fy, ...], ...] -> [[fx...], [fy...], ...]). */
function columns(rows) {
  const n = Math.min(6, rows[0].length);
  return Array.from({ length: n }, (_, j) => rows.map((r) => r[j] ?? null));
}

/** Every object in the result holding numeric arrays of >= MIN_SERIES points, as plots. */
function findSeries(result, name) {
  const groups = [];
  const visit = (node, path) => {
    if (Array.isArray(node)) {
      node.forEach((v, i) => isObject(v) && visit(v, [...path, v.name ?? v.label ?? String(i)]));
      return;
    }
    if (!isObject(node)) return;
    const lines = [];
    for (const [k, v] of Object.entries(node)) {
      if (isNumArray(v) && v.length >= MIN_SERIES) lines.push({ label: k, y: v });
      else if (Array.isArray(v) && v.length >= MIN_SERIES && v.every(isNumArray)) {
        columns(v).forEach((y, j) => lines.push({ label: `${k}[${j}]`, y }));
      } else if (isObject(v) || (Array.isArray(v) && v.some(isObject))) visit(v, [...path, k]);
    }
    if (lines.length) groups.push(...toPlots(lines, path, name));
  };
  visit(result, []);
  return groups;
}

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

/** Lines of one object -> plots: split by length, t/time as x, one y scale per unit (<= 2). */
function toPlots(lines, path, name) {
  const byLength = new Map();
  for (const l of lines) byLength.set(l.y.length, [...(byLength.get(l.y.length) ?? []), l]);
  const where = path.filter((p) => p !== "series").join(" / ");
  const out = [];
  for (const [n, ls] of byLength) {
    const xLine = ls.find((l) => X_KEYS.includes(l.label));
    const ys = ls.filter((l) => l !== xLine).slice(0, MAX_LINES);
    if (!ys.length) continue;
    const stride = Math.ceil(n / MAX_POINTS);
    const thin = (a) => (stride > 1 ? a.filter((_, i) => i % stride === 0) : a);
    const xLabel = xLine ? `${xLine.label} [s]` : "sample";
    // Lines sharing a unit share a y scale; a third unit starts another plot.
    const byUnit = new Map();
    for (const l of ys) {
      const u = unitOf(l.label);
      byUnit.set(u, [...(byUnit.get(u) ?? []), l]);
    }
    const units = [...byUnit.keys()];
    for (let k = 0; k < units.length; k += 2) {
      const pair = units.slice(k, k + 2);
      const members = pair.flatMap((u) => byUnit.get(u));
      const labels = members.map((l) => l.label);
      out.push({
        title: `${name}${where ? ` · ${where}` : ""}`,
        caption: `${labels.join(", ")} vs ${xLabel}${stride > 1 ? ` (every ${stride}th point)` : ""}`,
        xLabel,
        scales: Object.fromEntries(pair.map((u, j) => [`u${j}`, { label: u ? `[${u}]` : "", side: j ? "right" : "left" }])),
        series: members.map((l, i) => ({ label: l.label, scale: `u${pair.indexOf(unitOf(l.label))}`, ...style(l.label, i, labels) })),
        data: [thin(xLine ? xLine.y : Array.from({ length: n }, (_, i) => i)), ...members.map((l) => thin(l.y))],
      });
    }
  }
  return out;
}
