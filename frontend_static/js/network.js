// The console's network panel (issue 10): delay, jitter, loss, send rate (both directions),
// the passivity tool, and a readout of what the network does, from the stream's frames.
import { put } from "./api.js";
import { linePlot, RollingWindow } from "./plots.js";
import { store } from "./store.js";
import { $, fmt, showError } from "./ui.js";

const FIELDS = ["delay_ms", "jitter_ms", "loss", "rate_hz"];
/** Plotted time window [s]. */
const WINDOW_S = 10;

const energy = new RollingWindow(3, WINDOW_S);
let energyPlot = null;
let redrawPending = false;

export function initNetwork() {
  const form = $("#network-form");
  if (!form) return;
  form.addEventListener("submit", onApply);
  energyPlot = linePlot($("#plot-energy"), "live:energy", {
    title: "Energy through the network",
    xLabel: "t [s]",
    series: [
      { label: "in at master [J]", stroke: "#d55e00" },
      { label: "out at slave [J]", stroke: "#0072b2", dash: [6, 3] },
      { label: "generated [J]", stroke: "#000000" },
    ],
    scales: { y: { label: "energy [J]" } },
  });
  document.addEventListener("telesar:frame", (e) => showFrame(e.detail));
}

async function onApply(e) {
  e.preventDefault();
  const id = store.selectedId;
  if (!id) return;
  const status = $("#net-status");
  const body = {};
  for (const f of FIELDS) {
    const v = $(`#net-${f}`).value;
    if (v !== "") body[f] = Number(v);
  }
  status.textContent = "applying…";
  try {
    const base = `api/sessions/${encodeURIComponent(id)}`;
    await put(`${base}/network`, body);
    const tool = await put(`${base}/passivity`, { tool: $("#net-tool").value });
    status.textContent = `applied (passivity: ${tool?.tool ?? "?"})`;
  } catch (err) {
    status.textContent = "";
    showError(err, "network");
  }
}

function showFrame(frame) {
  const net = frame?.network;
  const pas = frame?.passivity;
  if (!net) return;
  const t = Number(frame.t);
  if (pas && Number.isFinite(t)) {
    energy.push(t, pas.energy_in_master_J, pas.energy_out_slave_J, pas.energy_generated_J);
    if (!redrawPending) {
      redrawPending = true;
      requestAnimationFrame(() => {
        redrawPending = false;
        energyPlot?.setData(energy.cols);
      });
    }
  }
  const s = net.to_slave;
  const m = net.to_master;
  $("#net-readout").textContent =
    `delay applied ${fmt(s.delay_ms, 3)} / ${fmt(m.delay_ms, 3)} ms (to slave / to master); ` +
    `lost ${s.lost}/${s.sent} and ${m.lost}/${m.sent}; ` +
    `network generated ${fmt(pas?.energy_generated_J ?? 0, 3)} J (${pas?.tool ?? "none"})`;
}
