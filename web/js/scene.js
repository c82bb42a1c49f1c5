// The 3D view: viser on its own port, embedded as an iframe (loaded when the tab is
// first opened, so a dashboard left on another tab costs no WebGL).

import { api, get, on } from "./api.js";
import { selectedCar } from "./cars.js";
import { $, showError, clearMsg, toast } from "./util.js";

let loaded = false;

/** viser's address as the browser must use it: a loopback host is replaced by the
 * dashboard's own host, so the view also works when the dashboard is opened remotely. */
export function viserAddress(viserUrl) {
  const u = new URL(viserUrl, location.href);
  const loop = ["127.0.0.1", "localhost", "0.0.0.0", "[::1]", "::1"];
  if (loop.includes(u.hostname) && !loop.includes(location.hostname)) u.hostname = location.hostname;
  return u.toString();
}

async function load() {
  const err = $("#scene-error");
  try {
    const s = await get("/api/scene");
    clearMsg(err);
    if (!s || !s.viser_url) throw new Error("the server gave no viser_url");
    const url = viserAddress(s.viser_url);
    const frame = $("#scene-frame");
    if (frame.dataset.src !== url) {
      frame.dataset.src = url;
      frame.src = url;
    }
    $("#scene-open").href = url;
    if (s.car) $("#scene-car").value = s.car;
    if (typeof s.deflection_scale === "number") $("#scene-scale").value = s.deflection_scale;
    showMode(s);
    loaded = true;
  } catch (e) {
    showError(err, e, "3D view: ");
  }
}

async function apply(ev) {
  ev.preventDefault();
  const err = $("#scene-error");
  clearMsg(err);
  const body = { car: $("#scene-car").value || selectedCar() };
  const scale = Number($("#scene-scale").value);
  if (Number.isFinite(scale) && scale > 0) body.deflection_scale = scale;
  try {
    await api("POST", "/api/scene", { json: body });
    toast(`3D view: ${body.car}, deflections × ${body.deflection_scale ?? "?"}`, "ok");
  } catch (e) {
    showError(err, e, "3D view: ");
  }
}

function showMode(s) {
  const playback = s.mode === "playback";
  const mode = $("#scene-mode");
  mode.dataset.mode = s.mode || "";
  mode.textContent = playback ? `playing back ${s.recording} (use the timeline in the view)`
    : "live";
  $("#scene-live").hidden = !playback;
}

/** Play a stored MCAP recording in the 3D view: the server runs the twin over it. */
export async function playRecording(name) {
  const err = $("#scene-error");
  clearMsg(err);
  try {
    const s = await api("POST", "/api/scene", { json: { recording: name } });
    showMode(s);
    toast(`3D view: playing back ${name}`, "ok");
  } catch (e) {
    showError(err, e, `play ${name}: `);
  }
}

async function backToLive() {
  const err = $("#scene-error");
  try {
    showMode(await api("POST", "/api/scene", { json: { mode: "live" } }));
  } catch (e) {
    showError(err, e, "3D view: ");
  }
}

export function initScene() {
  $("#scene-form").addEventListener("submit", apply);
  $("#scene-live").addEventListener("click", backToLive);
  on("tab", (tab) => { if (tab === "scene" && !loaded) load(); });
}
