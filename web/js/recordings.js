// Recordings: list, upload (with progress), download, delete, rate comfort, diagnose the
// gap; start and stop recording the bus; the header pill shows an active recording.

import { api, get, upload, emit, on } from "./api.js";
import { $, $$, el, fmtBytes, fmtDuration, fmtUtc, showError, showOk, clearMsg, every, toast } from "./util.js";
import { rateRecording } from "./comfort.js";
import { diagnoseRecording } from "./gap.js";
import { showTab } from "./tabs.js";
import { playRecording } from "./scene.js";

let recordings = [];
let active = { active: false };

function fillSelects() {
  for (const sel of $$("select.recording-select")) {
    const keep = sel.value;
    const names = recordings.map((r) => r.name);
    sel.replaceChildren(...(names.length ? names.map((n) => el("option", { value: n }, n)) : [el("option", { value: "" }, "(no recordings)")]));
    if (names.includes(keep)) sel.value = keep;
  }
}

function row(r) {
  const dl = el("a", { href: `/api/recordings/${encodeURIComponent(r.name)}`, download: r.name, class: "small" }, "download");
  const del = el("button", { type: "button", class: "link small danger-text", dataset: { delete: r.name } }, "delete");
  del.addEventListener("click", () => remove(r.name));
  const rate = el("button", { type: "button", class: "link small", dataset: { comfort: r.name } }, "comfort");
  rate.addEventListener("click", () => { showTab("comfort"); rateRecording(r.name); });
  const gap = el("button", { type: "button", class: "link small", dataset: { gap: r.name },
    title: "sim-to-real gap diagnosis of this recording" }, "gap");
  gap.addEventListener("click", () => { showTab("gap"); diagnoseRecording(r.name); });
  const actions = [dl, " ", rate, " ", gap, " ", del];
  if (r.format === "mcap") {
    const play = el("button", { type: "button", class: "link small", dataset: { play: r.name } }, "3D");
    play.addEventListener("click", () => { showTab("scene"); playRecording(r.name); });
    actions.splice(2, 0, " ", play);
  }
  return el("tr", { dataset: { name: r.name } },
    el("td", { class: "key" }, r.name),
    el("td", {}, r.format || ""),
    el("td", { class: "num" }, fmtBytes(r.size_bytes)),
    el("td", { class: "small" }, fmtUtc(r.created_utc)),
    el("td", { class: "num" }, fmtDuration(r.duration_s)),
    el("td", {}, ...actions));
}

export async function refreshRecordings() {
  try {
    const list = await get("/api/recordings");
    recordings = Array.isArray(list) ? list : [];
    clearMsg($("#rec-error"));
    $("#rec-table tbody").replaceChildren(...recordings.map(row));
    $("#rec-empty").hidden = recordings.length > 0;
    fillSelects();
    emit("recordings", recordings);
  } catch (e) {
    showError($("#rec-error"), e, "recordings: ");
  }
}

async function remove(name) {
  if (!window.confirm(`Delete the recording ${name} from the server?`)) return;
  try {
    await api("DELETE", `/api/recordings/${encodeURIComponent(name)}`);
    toast(`deleted ${name}`, "ok");
  } catch (e) {
    showError($("#rec-error"), e, `delete ${name}: `);
  }
  refreshRecordings();
}

async function doUpload(ev) {
  ev.preventDefault();
  const f = $("#rec-file").files[0];
  const err = $("#rec-error");
  clearMsg(err);
  if (!f) { showError(err, new Error("choose a file first")); return; }
  const bar = $("#rec-upload-progress");
  const btn = $("#rec-upload");
  bar.hidden = false;
  bar.value = 0;
  btn.disabled = true;
  try {
    const entry = await upload("/api/recordings", f, { onProgress: (x) => { bar.value = x; } });
    toast(`uploaded ${entry && entry.name ? entry.name : f.name}`, "ok");
    $("#rec-file").value = "";
  } catch (e) {
    showError(err, e, `upload ${f.name}: `);
  } finally {
    bar.hidden = true;
    btn.disabled = false;
    refreshRecordings();
  }
}

function renderActive() {
  const pill = $("#rec-status");
  const txt = $("#rec-active-text");
  if (active && active.active) {
    pill.dataset.state = "active";
    pill.textContent = `● rec ${active.name || ""}`;
    txt.textContent = `recording ${active.name || ""}: ${active.messages ?? "?"} messages, ${fmtDuration(active.elapsed_s)}`;
  } else {
    pill.dataset.state = "idle";
    pill.textContent = "rec: off";
    txt.textContent = "";
  }
  $("#rec-start").disabled = !!(active && active.active);
  $("#rec-stop").disabled = !(active && active.active);
}

async function refreshActive() {
  try {
    active = await get("/api/recordings/active");
    renderActive();
  } catch (e) {
    $("#rec-status").dataset.state = "bad";
    $("#rec-status").textContent = "rec: ?";
  }
}

async function startRec(ev) {
  ev.preventDefault();
  const err = $("#rec-ctl-error");
  clearMsg(err, $("#rec-ctl-ok"));
  const b = {};
  const name = $("#rec-name").value.trim();
  if (name) b.name = name;
  const keys = $("#rec-keys").value.split(/[\s,]+/).filter(Boolean);
  if (keys.length) b.keys = keys;
  try {
    const r = await api("POST", "/api/recordings/start", { json: b });
    showOk($("#rec-ctl-ok"), `recording ${r.name}`);
  } catch (e) {
    showError(err, e, "start: ");
  }
  refreshActive();
}

async function stopRec() {
  const err = $("#rec-ctl-error");
  clearMsg(err, $("#rec-ctl-ok"));
  try {
    const r = await api("POST", "/api/recordings/stop");
    const extra = Object.entries(r || {}).filter(([k]) => !["name", "messages", "dropped"].includes(k))
      .map(([k, v]) => `${k} ${typeof v === "number" ? +v.toFixed(3) : JSON.stringify(v)}`);
    showOk($("#rec-ctl-ok"), `stopped ${r.name}: ${r.messages} messages, ${r.dropped} dropped${extra.length ? "; " + extra.join(", ") : ""}`);
  } catch (e) {
    showError(err, e, "stop: ");
  }
  refreshActive();
  refreshRecordings();
}

export function initRecordings() {
  $("#rec-upload-form").addEventListener("submit", doUpload);
  $("#rec-start-form").addEventListener("submit", startRec);
  $("#rec-stop").addEventListener("click", stopRec);
  on("tab", (tab) => { if (["recordings", "comfort", "ident", "gap"].includes(tab)) refreshRecordings(); });
  refreshRecordings();
  refreshActive();
  every(2000, refreshActive);
  every(15000, refreshRecordings);
}
