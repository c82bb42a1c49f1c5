// Ride comfort: the `twin comfort --json` report of the live car's last window, of an
// uploaded file or of a stored recording; per axis A95 and max peak-to-peak (ISO 18738-1)
// and the weighted RMS against the VDI 2057 bands the paper cites.

import { api, get, on } from "./api.js";
import { selectedCar } from "./cars.js";
import { $, el, fmtNum, fmtFixed, isNum, showError, clearMsg, cssVar } from "./util.js";

// config/comfort.toml [vdi2057]; the report's own "vdi2057" object wins when it has one
const DEFAULT_BANDS = {
  perception_threshold_mps2: 0.015,
  barely_perceptible_low_mps2: 0.02,
  barely_perceptible_high_mps2: 0.8,
  rule_of_thumb_a95_per_rms: 4.0,
  rule_of_thumb_pkpk_per_rms: 8.0,
};
const AXES = [["x", "ax"], ["y", "ay"], ["z", "az"]];
let autoTimer = null;
let busy = false;

function bandsOf(report) {
  const v = report && report.vdi2057;
  const b = { ...DEFAULT_BANDS };
  if (v && typeof v === "object") {
    for (const k of Object.keys(DEFAULT_BANDS)) if (isNum(v[k])) b[k] = v[k];
    b.fromReport = true;
  }
  return b;
}

/** A log-scale strip 0.005 .. 2 m/s^2 with the bands and a marker at the weighted RMS. */
function bandStrip(rms, bands) {
  const lo = 0.005, hi = 2.0, W = 520, H = 34, y0 = 4, h = 14;
  const x = (v) => (Math.log10(Math.min(Math.max(v, lo), hi) / lo) / Math.log10(hi / lo)) * W;
  const svgNS = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(svgNS, "svg");
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.setAttribute("class", "band-svg");
  svg.setAttribute("preserveAspectRatio", "none");
  const rect = (a, b, color, title) => {
    const r = document.createElementNS(svgNS, "rect");
    r.setAttribute("x", x(a)); r.setAttribute("y", y0);
    r.setAttribute("width", Math.max(0, x(b) - x(a))); r.setAttribute("height", h);
    r.setAttribute("fill", color); r.setAttribute("opacity", "0.35");
    const t = document.createElementNS(svgNS, "title"); t.textContent = title; r.append(t);
    svg.append(r);
  };
  const b = bands;
  rect(lo, b.perception_threshold_mps2, cssVar("--ok"), "below perception threshold");
  rect(b.perception_threshold_mps2, b.barely_perceptible_low_mps2, "#8fbf5a", "perceptible");
  rect(b.barely_perceptible_low_mps2, b.barely_perceptible_high_mps2, cssVar("--warn"), "barely perceptible");
  rect(b.barely_perceptible_high_mps2, hi, cssVar("--bad"), "above barely perceptible");
  for (const v of [0.01, 0.1, 1]) {
    const t = document.createElementNS(svgNS, "text");
    t.setAttribute("x", x(v) + 2); t.setAttribute("y", H - 2); t.textContent = String(v);
    svg.append(t);
  }
  if (isNum(rms)) {
    const m = document.createElementNS(svgNS, "rect");
    m.setAttribute("x", x(rms) - 1.5); m.setAttribute("y", 0);
    m.setAttribute("width", 3); m.setAttribute("height", h + 8);
    m.setAttribute("fill", cssVar("--fg"));
    const t = document.createElementNS(svgNS, "title"); t.textContent = `weighted RMS ${fmtNum(rms, 3)} m/s²`; m.append(t);
    svg.append(m);
  }
  return svg;
}

function axisTable(report, bands) {
  const rows = AXES.map(([k, label]) => {
    const a = report[k] || {};
    const rt = a.rule_of_thumb || {};
    const win = Array.isArray(a.window_s) ? `${a.window || ""} ${fmtFixed(a.window_s[0], 2)}–${fmtFixed(a.window_s[1], 2)} s` : (a.window || "–");
    return el("tr", { dataset: { axis: k } },
      el("th", {}, `${k} (${label})`, el("div", { class: "muted small" }, a.weighting || "")),
      el("td", { class: "num", dataset: { field: "a95_pkpk" } }, fmtFixed(a.a95_pkpk, 3)),
      el("td", { class: "num", dataset: { field: "max_pkpk" } }, fmtFixed(a.max_pkpk, 3),
        isNum(a.t_max_pkpk_s) ? el("div", { class: "muted small" }, `at ${a.t_max_pkpk_s.toFixed(2)} s`) : null),
      el("td", { class: "num" }, isNum(a.n_pkpk) ? a.n_pkpk : "–"),
      el("td", { class: "num", dataset: { field: "rms_w" } }, fmtFixed(a.rms_w, 4)),
      el("td", { class: "band" },
        el("span", { class: "band-name", dataset: { band: a.vdi2057_band || "" } }, a.vdi2057_band || "–"),
        bandStrip(a.rms_w, bands)),
      el("td", { class: "num rule-of-thumb" }, fmtFixed(rt.a95_pkpk_from_rms_x4, 3)),
      el("td", { class: "num rule-of-thumb" }, fmtFixed(rt.pkpk_from_rms_x8, 3)),
      el("td", { class: "small" }, win));
  });
  return el("table", { class: "data comfort-axes", id: "comfort-axes" },
    el("thead", {}, el("tr", {},
      el("th", {}, "axis"),
      el("th", { class: "num", title: "ISO 18738-1: the smallest peak-to-peak that 95 % of them do not exceed" }, "A95 pk-pk (m/s²)"),
      el("th", { class: "num" }, "max pk-pk (m/s²)"),
      el("th", { class: "num" }, "n pk-pk"),
      el("th", { class: "num", title: "ISO 2631-1 weighted RMS (Wd on x, y; Wk on z)" }, "weighted RMS (m/s²)"),
      el("th", {}, "VDI 2057 band (weighted RMS)"),
      el("th", { class: "num", title: `rule of thumb, not a standard: A95 ≈ ${bands.rule_of_thumb_a95_per_rms} × RMS` }, `A95 ≈ ${bands.rule_of_thumb_a95_per_rms}·RMS`),
      el("th", { class: "num", title: `rule of thumb, not a standard: pk-pk ≈ ${bands.rule_of_thumb_pkpk_per_rms} × RMS` }, `pk-pk ≈ ${bands.rule_of_thumb_pkpk_per_rms}·RMS`),
      el("th", {}, "window"))),
    el("tbody", {}, rows));
}

function kv(pairs) {
  return el("dl", { class: "kv" }, pairs.flatMap(([k, v]) => [el("dt", {}, k), el("dd", {}, v)]));
}

function motionBlock(m, note) {
  if (!m) return el("div", {}, el("h3", {}, "Motion"), el("p", { class: "muted small" }, note || "no travel in this record: vibration over the whole record"));
  const dir = m.direction > 0 ? "up" : m.direction < 0 ? "down" : "–";
  return el("div", {}, el("h3", {}, `Motion (${dir})`), kv([
    ["max acceleration", `${fmtFixed(m.max_acceleration_mps2, 3)} m/s²`],
    ["A95 acceleration", `${fmtFixed(m.a95_acceleration_mps2, 3)} m/s²`],
    ["max deceleration", `${fmtFixed(m.max_deceleration_mps2, 3)} m/s²`],
    ["A95 deceleration", `${fmtFixed(m.a95_deceleration_mps2, 3)} m/s²`],
    ["max jerk", `${fmtFixed(m.max_jerk_mps3, 3)} m/s³`],
    ["max velocity", `${fmtFixed(m.max_velocity_mps, 3)} m/s`],
    ["V95", `${fmtFixed(m.v95_mps, 3)} m/s`],
    ["travel", `${fmtFixed(m.travel_distance_m, 2)} m in ${fmtFixed(m.travel_time_s, 2)} s`],
  ]));
}

function boundariesBlock(b) {
  if (!b || typeof b !== "object") return null;
  const pairs = [];
  const names = [["travel", "travel"], ["ride", "ride"], ["inner", "inner"],
    ["constant_acceleration", "const. accel."], ["constant_velocity", "const. velocity"],
    ["constant_deceleration", "const. decel."]];
  for (const [k, label] of names) {
    const a = b[`${k}_start_s`], z = b[`${k}_stop_s`];
    if (isNum(a) || isNum(z)) pairs.push([label, `${fmtFixed(a, 2)} – ${fmtFixed(z, 2)} s`]);
  }
  return pairs.length ? el("div", {}, el("h3", {}, "Boundaries (ISO 18738-1)"), kv(pairs)) : null;
}

export function renderReport(report, origin) {
  const out = $("#comfort-result");
  const bands = bandsOf(report);
  const src = [
    ["from", origin],
    ["source", report.source || "–"],
    ["format", report.format || "–"],
    ["sampling", isNum(report.fs_hz) ? `${fmtNum(report.fs_hz)} Hz${report.resampled ? " (resampled)" : ""}` : "–"],
    ["duration", isNum(report.duration_s) ? `${report.duration_s.toFixed(2)} s` : "–"],
    ["evaluated", new Date().toLocaleTimeString("en-GB")],
  ];
  const bandNote = el("p", { class: "muted small" },
    `VDI 2057 bands (weighted RMS): perception threshold ${bands.perception_threshold_mps2} m/s², ` +
    `barely perceptible ${bands.barely_perceptible_low_mps2} to ${bands.barely_perceptible_high_mps2} m/s²` +
    (bands.fromReport ? "" : " (config/comfort.toml defaults; the report gave none)") +
    `. The ≈·RMS columns are the paper's rules of thumb, not measured values.`);
  out.replaceChildren(
    kv(src),
    axisTable(report, bands),
    bandNote,
    el("div", { class: "cols" }, motionBlock(report.motion, report.motion_note), boundariesBlock(report.boundaries)));
  out.dataset.state = "report";
}

async function run(label, fn) {
  if (busy) return;
  busy = true;
  const err = $("#comfort-error");
  clearMsg(err);
  const out = $("#comfort-result");
  out.dataset.state = "loading";
  out.style.opacity = "0.5";
  try {
    const report = await fn();
    renderReport(report, label);
  } catch (e) {
    out.dataset.state = "error";
    if (e && e.status === 422 && label.startsWith("live")) showError(err, e, "no report yet: ");
    else showError(err, e);
  } finally {
    out.style.opacity = "";
    busy = false;
  }
}

function liveReport() {
  const car = $("#comfort-car").value || selectedCar();
  const w = Number($("#comfort-window").value) || 30;
  if (!car) { showError($("#comfort-error"), new Error("no car to evaluate")); return; }
  return run(`live ${car}, last ${w} s`, () => get(`/api/comfort?car=${encodeURIComponent(car)}&window_s=${encodeURIComponent(w)}`));
}

export function rateRecording(name) {
  return run(`recording ${name}`, () => api("POST", "/api/comfort", { json: { recording: name } }));
}

export function initComfort() {
  $("#comfort-live-form").addEventListener("submit", (ev) => { ev.preventDefault(); liveReport(); });
  $("#comfort-upload-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const f = $("#comfort-file").files[0];
    if (!f) { showError($("#comfort-error"), new Error("choose a file first")); return; }
    const fd = new FormData();
    fd.append("file", f, f.name);
    run(`file ${f.name}`, () => api("POST", "/api/comfort", { form: fd }));
  });
  $("#comfort-rec-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const name = $("#comfort-recording").value;
    if (!name) { showError($("#comfort-error"), new Error("no recording chosen")); return; }
    rateRecording(name);
  });
  $("#comfort-auto").addEventListener("change", (ev) => {
    clearInterval(autoTimer);
    if (ev.target.checked) {
      liveReport();
      autoTimer = setInterval(() => { if (!document.hidden) liveReport(); }, 10000);
    }
  });
  on("car", () => {
    const out = $("#comfort-result");
    if ($("#comfort-auto").checked) liveReport();
    else if (out.dataset.state === "report") out.dataset.stale = "car changed";
  });
}
