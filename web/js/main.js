// Entry point of the dashboard: token, tabs, server status, then the panels.

import { get, on, getToken, setToken, initTokenFromUrl } from "./api.js";
import { $, every, fmtDuration, toast } from "./util.js";
import { initTabs, showInitialTab } from "./tabs.js";
import { initCars } from "./cars.js";
import { initLive } from "./live.js";
import { initComfort } from "./comfort.js";
import { initIdent } from "./ident.js";
import { initGap } from "./gap.js";
import { initParams } from "./params.js";
import { initRecordings } from "./recordings.js";
import { initScene } from "./scene.js";

function renderToken() {
  const t = getToken();
  const b = $("#token-button");
  b.textContent = t ? "token: set" : "token: none";
  b.dataset.state = t ? "ok" : "warn";
  b.title = t ? "changes are sent with the token; click to change it" : "no token: changes will be refused (401); click to enter it";
}

function initAuthUi() {
  const dialog = $("#token-dialog");
  $("#token-button").addEventListener("click", () => {
    $("#token-input").value = "";
    dialog.showModal();
  });
  $("#token-form").addEventListener("submit", (ev) => {
    const action = ev.submitter ? ev.submitter.value : "save";
    if (action === "save" && $("#token-input").value.trim()) setToken($("#token-input").value.trim());
    if (action === "clear") setToken(null);
  });
  on("token", () => { renderToken(); $("#auth-banner").hidden = true; });
  on("unauthorized", (err) => {
    const banner = $("#auth-banner");
    $("#auth-banner-text").textContent = getToken()
      ? "The server refused the token kept in this browser: it is not the one this server was started with."
      : "This browser has no token yet, and changes need one.";
    banner.hidden = false;
  });
  $("#auth-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const v = $("#auth-token-input").value.trim();
    if (v) { setToken(v); $("#auth-token-input").value = ""; toast("token saved; repeat the action", "ok"); }
  });
  $("#auth-dismiss").addEventListener("click", () => { $("#auth-banner").hidden = true; });
  renderToken();
}

async function refreshHealth() {
  const pill = $("#server-status");
  try {
    const h = await get("/api/health");
    pill.dataset.state = h.status === "ok" ? "ok" : "warn";
    pill.textContent = `server ${h.status}${h.version ? " v" + h.version : ""}`;
    pill.title = `up ${fmtDuration(h.uptime_s)}; GET /api/health`;
  } catch (e) {
    pill.dataset.state = "bad";
    pill.textContent = "server unreachable";
    pill.title = e.message;
  }
}

function main() {
  initTokenFromUrl();
  initAuthUi();
  initTabs();
  initLive();
  initComfort();
  initIdent();
  initGap();
  initParams();
  initRecordings();
  initScene();
  initCars();
  showInitialTab();
  refreshHealth();
  every(5000, refreshHealth);
  window.addEventListener("unhandledrejection", (ev) => {
    // every panel handles its own errors; anything left is shown, not lost in the console
    ev.preventDefault();
    toast(`unexpected: ${ev.reason && ev.reason.message ? ev.reason.message : ev.reason}`, "error");
  });
  document.body.dataset.ready = "true";
}

main();
