// Entry point of the console page: wires the panels and polls the server's health.

import { get } from "./api.js";
import { initExperiments } from "./experiments.js";
import { initLive } from "./live.js";
import { initPacing } from "./pacing.js";
import { initRecordings } from "./recordings.js";
import { initNetwork } from "./network.js";
import { initSessions, refresh } from "./sessions.js";
import { sessionId, store } from "./store.js";
import { $, showError } from "./ui.js";

const HEALTH_MS = 5000;

async function health() {
  const pill = $("#health");
  try {
    const h = await get("api/health");
    const version = h?.version ? ` ${h.version}` : "";
    pill.textContent = `server: ok${version}`;
    pill.className = "pill pill-ok";
    pill.title = JSON.stringify(h);
  } catch (err) {
    pill.textContent = "server: unreachable";
    pill.className = "pill pill-bad";
    pill.title = err.message;
  }
}

async function main() {
  initSessions();
  initLive();
  initNetwork();
  initExperiments();
  initRecordings();
  initPacing();
  health();
  setInterval(health, HEALTH_MS);
  try {
    await store.loadLaws();
  } catch (err) {
    showError(err, "laws");
  }
  await refresh();
  // Show the first (default) session live, so the page is useful at once.
  if (!store.selectedId && store.sessions.length) store.select(sessionId(store.sessions[0]));
  document.body.dataset.ready = "true";
}

main();
