// Parameters: the set in force (key, value, unit, table1/chosen), edits saved as a new
// version (PUT /api/params; a 422 shows the server's reason and nothing changes), the
// versions with activate, and the modes of the set in force.

import { api, get, on } from "./api.js";
import { $, el, fmtNum, fmtUtc, fmtValue, showError, showOk, clearMsg, toast } from "./util.js";

let set = null;            // GET /api/params
let versions = [];
const pending = new Map(); // key -> new value (parsed JSON)
let editing = null;        // key whose value cell is open

function sameValue(a, b) {
  return JSON.stringify(a) === JSON.stringify(b);
}

function parseValue(text, old) {
  const t = text.trim();
  if (typeof old === "string" && !/^["[{]/.test(t)) return t; // a bare string
  try {
    return JSON.parse(t);
  } catch (e) {
    throw new Error(`not a JSON value: ${t} (numbers as 1.5e3, vectors as [a, b, c])`);
  }
}

function renderPending() {
  const bar = $("#params-edit-bar");
  bar.hidden = pending.size === 0;
  $("#params-pending").textContent = pending.size
    ? `${pending.size} change${pending.size > 1 ? "s" : ""}: ${Array.from(pending.keys()).join(", ")}` : "";
}

function openEditor(td, item) {
  if (editing) return;
  editing = item.key;
  const cur = pending.has(item.key) ? pending.get(item.key) : item.value;
  const ta = el("textarea", { class: "value-edit", rows: Array.isArray(cur) && Array.isArray(cur[0]) ? cur.length : 1, spellcheck: "false" });
  ta.value = JSON.stringify(cur);
  const err = el("div", { class: "error-line small", hidden: true });
  const ok = el("button", { type: "button", class: "small primary" }, "OK");
  const cancel = el("button", { type: "button", class: "small" }, "Cancel");
  const done = () => { editing = null; renderTable(); };
  const accept = () => {
    try {
      const v = parseValue(ta.value, item.value);
      if (sameValue(v, item.value)) pending.delete(item.key); else pending.set(item.key, v);
      renderPending();
      done();
    } catch (e) { showError(err, e); }
  };
  ok.addEventListener("click", accept);
  cancel.addEventListener("click", done);
  ta.addEventListener("keydown", (ev) => {
    if (ev.key === "Enter" && !ev.shiftKey) { ev.preventDefault(); accept(); }
    if (ev.key === "Escape") done();
  });
  td.replaceChildren(ta, el("div", { class: "buttons" }, ok, cancel), err);
  ta.focus();
}

function renderTable() {
  const tbody = $("#params-table tbody");
  editing = null; // a re-render closes an open editor
  if (!set) { tbody.replaceChildren(); return; }
  const q = $("#params-filter").value.trim().toLowerCase();
  const chosenOnly = $("#params-chosen-only").checked;
  const rows = (set.values || []).filter((it) =>
    (!q || it.key.toLowerCase().includes(q) || (it.description || "").toLowerCase().includes(q)) &&
    (!chosenOnly || it.source === "chosen"));
  tbody.replaceChildren(...rows.map((it) => {
    const edited = pending.has(it.key);
    const valueTd = el("td", { class: `value${edited ? " edited" : ""}`, title: edited ? `in force: ${fmtValue(it.value)}` : "" },
      fmtValue(edited ? pending.get(it.key) : it.value));
    const editBtn = el("button", { type: "button", class: "link small", dataset: { edit: it.key } }, edited ? "edit ✎" : "edit");
    editBtn.addEventListener("click", () => openEditor(valueTd, it));
    const tr = el("tr", { dataset: { key: it.key } },
      el("td", { class: "key", title: it.description || "" }, it.key, it.description ? el("div", { class: "muted small" }, it.description) : null),
      valueTd,
      el("td", { class: "small" }, it.unit || ""),
      el("td", {}, el("span", { class: "badge", dataset: { source: it.source } }, it.source || "")),
      el("td", {}, editBtn));
    return tr;
  }));
}

async function loadSet() {
  try {
    set = await get("/api/params");
    clearMsg($("#params-error"));
    $("#params-version").textContent = `version ${set.version}`;
    $("#params-meta").textContent = [set.note, set.created_utc ? `created ${fmtUtc(set.created_utc)} UTC` : "", set.source ? `from ${set.source}` : ""]
      .filter(Boolean).join(" · ");
    $("#params-table").dataset.version = String(set.version);
    // edits that now equal the set in force are done
    for (const [k, v] of pending) {
      const it = (set.values || []).find((x) => x.key === k);
      if (!it || sameValue(it.value, v)) pending.delete(k);
    }
    renderPending();
    renderTable();
  } catch (e) {
    showError($("#params-error"), e, "parameters: ");
  }
}

async function loadVersions() {
  try {
    versions = await get("/api/params/versions");
    clearMsg($("#versions-error"));
    const list = (Array.isArray(versions) ? versions : []).slice().reverse();
    $("#versions-table tbody").replaceChildren(...list.map((v) => {
      const view = el("button", { type: "button", class: "link small" }, "view");
      view.addEventListener("click", () => viewVersion(v.version));
      const act = el("button", { type: "button", class: "small", disabled: v.active, dataset: { activate: v.version } },
        v.active ? "in force" : "activate");
      act.addEventListener("click", () => activate(v.version));
      const changed = (v.changed || []).length ? el("div", { class: "muted small mono" }, v.changed.join(", ")) : null;
      return el("tr", { dataset: { version: v.version }, "aria-selected": v.active ? "true" : "false" },
        el("td", {}, String(v.version)), el("td", { class: "small nowrap" }, fmtUtc(v.created_utc).replace(" ", "\n")),
        el("td", {}, v.note || "", changed), el("td", {}, view, act));
    }));
  } catch (e) {
    showError($("#versions-error"), e, "versions: ");
  }
}

/** A mode-shape entry; round-off of a normalized shape (1e-15) reads as 0. */
function shapeNum(x) {
  return typeof x === "number" && Math.abs(x) < 1e-6 ? "0" : fmtNum(x, 2);
}

async function loadModes() {
  try {
    const m = await get("/api/model/modes");
    clearMsg($("#modes-error"));
    $("#modes-table tbody").replaceChildren(...(m.modes || []).map((mode) => {
      const shape = mode.shape && typeof mode.shape === "object"
        ? (Array.isArray(mode.shape) ? mode.shape.map(shapeNum).join(", ")
          : Object.entries(mode.shape).map(([k, x]) => `${k} ${shapeNum(x)}`).join(", "))
        : "";
      return el("tr", {}, el("td", { class: "num" }, fmtNum(mode.f_hz, 4)), el("td", { class: "num" }, fmtNum(mode.zeta, 3)),
        el("td", { class: "small mono" }, shape));
    }));
  } catch (e) {
    showError($("#modes-error"), e, "modes: ");
  }
}

async function viewVersion(v) {
  try {
    const s = await get(`/api/params/versions/${encodeURIComponent(v)}`);
    const box = $("#version-view");
    box.hidden = false;
    $("#version-view-v").textContent = String(s.version ?? v);
    $("#version-view-meta").textContent = [s.note, s.created_utc ? `${fmtUtc(s.created_utc)} UTC` : ""].filter(Boolean).join(" · ");
    const now = new Map((set?.values || []).map((x) => [x.key, x.value]));
    const items = (s.values || []).slice().sort((a, b) => Number(sameValue(now.get(a.key), a.value)) - Number(sameValue(now.get(b.key), b.value)));
    $("#version-view-table tbody").replaceChildren(...items.map((it) => {
      const same = sameValue(now.get(it.key), it.value);
      return el("tr", {}, el("td", { class: "key" }, it.key), el("td", { class: "value" }, fmtValue(it.value)),
        el("td", { class: "small" + (same ? " muted" : "") }, same ? "same" : `in force: ${fmtValue(now.get(it.key))}`));
    }));
  } catch (e) {
    showError($("#versions-error"), e);
  }
}

async function activate(v) {
  clearMsg($("#versions-error"), $("#params-ok"));
  try {
    await api("POST", `/api/params/versions/${encodeURIComponent(v)}/activate`);
    showOk($("#params-ok"), `version ${v} is in force again`);
    await refreshAll();
  } catch (e) {
    showError($("#versions-error"), e, `activate ${v}: `);
  }
}

async function save() {
  const err = $("#params-error");
  clearMsg(err, $("#params-ok"));
  if (!pending.size) return;
  const note = $("#params-note").value.trim();
  if (!note) { showError(err, new Error("write a note: why these values (it goes with the version)")); $("#params-note").focus(); return; }
  const btn = $("#params-save");
  btn.disabled = true;
  try {
    const s = await api("PUT", "/api/params", { json: { values: Object.fromEntries(pending), note } });
    pending.clear();
    $("#params-note").value = "";
    showOk($("#params-ok"), `saved: version ${s.version} is in force`);
    await refreshAll();
  } catch (e) {
    // 422: the server's reason; the set in force stays and the edits stay for a fix
    showError(err, e, "not saved, the set in force is unchanged: ");
  } finally {
    btn.disabled = false;
  }
}

async function refreshAll() {
  await loadSet();
  await Promise.all([loadVersions(), loadModes()]);
}

export function initParams() {
  $("#params-filter").addEventListener("input", renderTable);
  $("#params-chosen-only").addEventListener("change", renderTable);
  $("#params-save").addEventListener("click", save);
  $("#params-discard").addEventListener("click", () => { pending.clear(); editing = null; renderPending(); renderTable(); clearMsg($("#params-error")); });
  $("#version-view-close").addEventListener("click", () => { $("#version-view").hidden = true; });
  let loaded = false;
  on("tab", (tab) => {
    if (tab !== "params") return;
    if (!loaded) { loaded = true; refreshAll(); } else { loadSet(); loadVersions(); }
  });
  on("params-changed", (s) => {
    if (s && s.version != null) toast(`parameter version ${s.version} is in force`, "ok");
    if (loaded) refreshAll();
  });
}
