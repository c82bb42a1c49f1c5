// Entry point of the dashboard: token, tabs, server status, then the panels.

import { get, on, getToken, setToken, initTokenFromUrl } from "./api.js";
import { $, el, every, fmtDuration, toast } from "./util.js";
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

/** The pill: ok (green) only when every part is up; degraded (amber) with the reasons
 *  in its title and in the banner below the header (a failed car, the emulator down or
 *  restarting, no bus session); unreachable (red). */
async function refreshHealth() {
  const pill = $("#server-status");
  const banner = $("#health-banner");
  try {
    const h = await get("/api/health");
    const reasons = Array.isArray(h.reasons) ? h.reasons : [];
    const ok = h.status === "ok";
    pill.dataset.state = ok ? "ok" : "warn";
    pill.textContent = `server ${h.status}${h.version ? " v" + h.version : ""}`;
    const restarts = h.emulator_restarts ? `; emulator restarted ${h.emulator_restarts}x (last exit code ${h.emulator_last_exit_code})` : "";
    pill.title = (ok ? "" : reasons.join("\n") + "\n") + `up ${fmtDuration(h.uptime_s)}${restarts}; GET /api/health`;
    $("#health-reasons").replaceChildren(...reasons.map((r) => el("li", {}, r)));
    banner.hidden = ok;
  } catch (e) {
    pill.dataset.state = "bad";
    pill.textContent = "server unreachable";
    pill.title = e.message;
    $("#health-reasons").replaceChildren(el("li", {}, "server unreachable: " + e.message));
    banner.hidden = false;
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
