// Sim-to-real gap diagnosis: POST /api/gap on a stored recording or a live car's last
// window, then the verdict, the gap map (axis x frequency band, before or after the
// best effect), the ranking of candidate effects, the gap figures per axis and the
// measured / twin / twin-plus-effect signals.

import { api, get, on } from "./api.js";
import { selectedCar } from "./cars.js";
import { $, $$, el, fmtNum, fmtFixed, fmtUtc, isNum, showError, clearMsg, cssVar, axisSize } from "./util.js";

const SVG = "http://www.w3.org/2000/svg";
// a perceptually ordered ramp (viridis stops), share 0 .. the map's largest share
const RAMP = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
let result = null;       // the diagnosis shown
let running = false;
let tick = null;         // the elapsed-time display while a request is out
let signalsPlot = null;

function svgEl(tag, attrs = {}, text) {
  const n = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== undefined && v !== null) n.setAttribute(k, String(v));
  if (text !== undefined) n.textContent = text;
  return n;
}

function rampColor(x) {
  const t = Math.min(Math.max(isNum(x) ? x : 0, 0), 1) * (RAMP.length - 1);
  const i = Math.min(Math.floor(t), RAMP.length - 2);
  const f = t - i;
  const c = RAMP[i].map((a, k) => Math.round(a + f * (RAMP[i + 1][k] - a)));
  return { fill: `rgb(${c[0]},${c[1]},${c[2]})`, light: 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2] > 140 };
}

const pct = (x) => (isNum(x) ? `${(x * 100).toFixed(x < 0.1 ? 1 : 0)} %` : "–");
const bandText = (b) => (Array.isArray(b) ? `${fmtNum(b[0], 3)}–${fmtNum(b[1], 3)}` : "?");
const effectName = (e) => (e ? String(e).replaceAll("_", " ") : "–");
/** What "twin + ..." adds: the effects found, one after the other (none: nothing). */
const fixName = (r) => ((r && r.found && r.found.length) ? r.found.map(effectName).join(" + ") : null);
const plusFix = (r) => (fixName(r) ? `twin + ${fixName(r)}` : "twin, no effect found");

// ---------------------------------------------------------------- gap map

/** The map as an SVG grid: one row per axis, one column per band, colour = share. */
function heatmap(map, after) {
  const axes = Array.isArray(map?.axes) ? map.axes : [];
  const bands = Array.isArray(map?.bands_hz) ? map.bands_hz : [];
  const grid = after ? map?.share_after : map?.share;
  const box = el("div", { id: "gap-map", class: "gap-map", dataset: { mode: after ? "after" : "before", cells: "0" } });
  if (!axes.length || !bands.length || !Array.isArray(grid)) {
    box.append(el("p", { class: "muted small" }, after ? "no map after the fix in this result" : "no gap map in this result"));
    return box;
  }
  // one colour scale for both maps, so that "after" shows how much of the peak is left
  let top = 0;
  for (const g of [map.share, map.share_after]) for (const row of g || []) for (const v of row || []) if (isNum(v)) top = Math.max(top, v);
  top = top || 1;
  const L = 36, T = 8, B = 54, R = 8, cw = Math.max(14, Math.min(56, 620 / bands.length)), ch = 30;
  const W = L + cw * bands.length + R, H = T + ch * axes.length + B;
  const svg = svgEl("svg", { viewBox: `0 0 ${W} ${H}`, class: "gap-map-svg", width: W, height: H, role: "img",
    "aria-label": `gap map ${after ? "after the fix" : "before"}: share of the gap per axis and frequency band` });
  let cells = 0;
  axes.forEach((axis, i) => {
    svg.append(svgEl("text", { x: L - 6, y: T + ch * i + ch / 2 + 4, "text-anchor": "end", class: "axis-label" }, axis));
    bands.forEach((band, j) => {
      const v = Array.isArray(grid[i]) ? grid[i][j] : null;
      const c = rampColor(isNum(v) ? v / top : 0);
      const r = svgEl("rect", { x: L + cw * j, y: T + ch * i, width: cw - 1, height: ch - 1, fill: isNum(v) ? c.fill : "none",
        "data-axis": axis, "data-band": j, "data-share": isNum(v) ? v : "" });
      r.append(svgEl("title", {}, `${axis}, ${bandText(band)} Hz: ${pct(v)} of the gap`));
      svg.append(r);
      if (isNum(v) && v >= 0.02 && cw >= 26) {
        svg.append(svgEl("text", { x: L + cw * j + cw / 2 - 0.5, y: T + ch * i + ch / 2 + 4, "text-anchor": "middle",
          class: c.light ? "cell-label dark" : "cell-label" }, (v * 100).toFixed(0)));
      }
      cells++;
    });
  });
  // band edges along the bottom, rotated so that narrow columns keep readable labels
  bands.forEach((band, j) => {
    const x = L + cw * j + cw / 2, y = T + ch * axes.length + 6;
    svg.append(svgEl("text", { x, y, transform: `rotate(-55 ${x} ${y})`, "text-anchor": "end", class: "band-label" }, bandText(band)));
  });
  svg.append(svgEl("text", { x: W - R, y: H - 2, "text-anchor": "end", class: "band-label" }, "Hz"));
  box.dataset.cells = String(cells);
  box.append(svg, legend(top, after));
  return box;
}

function legend(top, after) {
  const stops = RAMP.map((c, i) => `rgb(${c.join(",")}) ${(i / (RAMP.length - 1)) * 100}%`).join(", ");
  return el("div", { class: "gap-legend small" },
    el("span", {}, "0"), el("span", { class: "gap-ramp", style: `background: linear-gradient(to right, ${stops})` }),
    el("span", {}, `${pct(top)} of the gap`),
    el("span", { class: "muted" }, `numbers in the cells: % of the gap ${after ? "left after" : "before"} the fix, per axis and band`));
}

function mapPanel(r) {
  const after = $("#gap-map-after") ? $("#gap-map-after").checked : false;
  const where = (r.where || []).map((w) => el("li", { dataset: { axis: w.axis } },
    `${w.axis}, ${fmtNum(w.f_lo_hz, 3)}–${fmtNum(w.f_hi_hz, 3)} Hz: ${pct(w.share)}`));
  const canFix = !!(r.map?.share_after && fixName(r));
  const toggle = el("label", { class: "small", title: canFix ? "the gap left with the effect found in the twin" : "no effect was found" },
    el("input", { type: "checkbox", id: "gap-map-after", checked: (after && canFix) || undefined, disabled: canFix ? undefined : true }),
    ` after the fix (${fixName(r) || "none found"})`);
  toggle.querySelector("input").addEventListener("change", () => {
    $("#gap-map").replaceWith(heatmap(result.map, $("#gap-map-after").checked));
  });
  return el("div", { class: "panel" },
    el("div", { class: "panel-head" }, el("h2", {}, "Gap map: where the twin misses"), el("div", { class: "controls" }, toggle)),
    heatmap(r.map, after && canFix),
    where.length ? el("div", {}, el("h3", {}, "Largest parts"), el("ul", { class: "gap-where small", id: "gap-where" }, where)) : null);
}

// ---------------------------------------------------------------- figures

/** A95 by ride-quality axis: the result gives {x, y, z} per signal (or one number). */
function a95Rows(g) {
  const sig = [["measured", g.a95_measured_m_s2], ["twin", g.a95_twin_m_s2], ["after", g.a95_after_m_s2]];
  const perAxis = sig.some(([, v]) => v && typeof v === "object");
  const keys = perAxis ? Array.from(new Set(sig.flatMap(([, v]) => (v && typeof v === "object" ? Object.keys(v) : [])))) : [""];
  const pick = (v, k) => (perAxis ? (v && typeof v === "object" ? v[k] : null) : v);
  return { keys, perAxis, rows: keys.map((k) => el("tr", { dataset: { axis: k || "all" } },
    el("th", {}, k || "–"),
    ...sig.map(([name, v]) => el("td", { class: "num", dataset: { field: name } }, fmtFixed(pick(v, k), 4))),
    el("td", { class: "num muted", dataset: { field: "error_before" } }, fmtFixed(pick(g.a95_error_before, k), 4)),
    el("td", { class: "num muted", dataset: { field: "error_after" } }, fmtFixed(pick(g.a95_error_after, k), 4)))) };
}

function figuresPanel(r) {
  const g = r.gap || {};
  const nb = g.nrmse_before || {}, na = g.nrmse_after || {};
  const axes = Array.from(new Set([...(r.map?.axes || []), ...Object.keys(nb), ...Object.keys(na)]));
  const rows = axes.map((a) => {
    const b = nb[a], f = na[a];
    return el("tr", { dataset: { axis: a } }, el("th", {}, a),
      el("td", { class: "num", dataset: { field: "nrmse_before" } }, fmtFixed(b, 4)),
      el("td", { class: "num", dataset: { field: "nrmse_after" } }, fmtFixed(f, 4)),
      el("td", { class: "num muted" }, isNum(b) && isNum(f) && b > 0 ? pct(1 - f / b) : "–"));
  });
  const eff = plusFix(r);
  const a95 = a95Rows(g);
  const band = g.band && typeof g.band === "object" ? g.band : null;
  const units = r.units || {};
  const totals = [
    ["gap before", g.before, "before"], ["gap after", g.after, "after"], ["noise floor", r.noise_floor, "noise_floor"],
    ["excess before", g.excess_before, "excess_before"], ["excess after", g.excess_after, "excess_after"]]
    .filter(([, v]) => v !== undefined);
  return el("div", { class: "panel" },
    el("h2", {}, "Gap figures"),
    el("dl", { class: "kv", id: "gap-totals" }, totals.flatMap(([k, v, f]) => [el("dt", {}, k), el("dd", { dataset: { field: f } }, fmtNum(v, 4))])),
    units.gap || units.excess ? el("p", { class: "muted small" }, [units.gap ? `gap: ${units.gap}` : null, units.excess ? `excess: ${units.excess}` : null].filter(Boolean).join("; ")) : null,
    band ? el("p", { class: "small", id: "gap-band" }, `largest cell: ${band.axis}, ${fmtNum(band.f_lo_hz, 3)}–${fmtNum(band.f_hi_hz, 3)} Hz, excess ${fmtNum(band.excess_before, 3)} → ${fmtNum(band.excess_after, 3)}`) : null,
    el("table", { class: "data small", id: "gap-nrmse" },
      el("thead", {}, el("tr", {}, el("th", {}, "axis"),
        el("th", { class: "num", title: "normalised RMS of measured − twin" }, "NRMSE twin"),
        el("th", { class: "num" }, `NRMSE ${eff}`), el("th", { class: "num" }, "smaller by"))),
      el("tbody", {}, rows)),
    el("h3", { class: "spaced" }, "A95 peak-to-peak (ISO 18738-1, m/s²)"),
    el("table", { class: "data small", id: "gap-a95" },
      el("thead", {}, el("tr", {}, el("th", {}, "axis"), el("th", { class: "num" }, "measured"), el("th", { class: "num" }, "twin"),
        el("th", { class: "num" }, eff), el("th", { class: "num", title: "|twin − measured|" }, "error twin"),
        el("th", { class: "num", title: `|${eff} − measured|` }, "error after"))),
      el("tbody", {}, a95.rows)));
}

// ---------------------------------------------------------------- ranking

function paramsText(p) {
  if (!p || typeof p !== "object") return "–";
  const parts = Object.entries(p).map(([k, v]) => `${k} = ${Array.isArray(v) ? "[" + v.map((x) => fmtNum(x, 3)).join(", ") + "]" : fmtNum(v, 4)}`);
  return parts.length ? parts.join(", ") : "–";
}

function rankingPanel(r) {
  const found = new Set(r.found || []);
  const rows = (r.ranking || []).map((x, i) => el("tr", {
    dataset: { effect: x.effect, rank: i + 1 }, class: found.has(x.effect) ? "found" : undefined },
  el("td", { class: "num" }, String(i + 1)),
  el("td", {}, el("strong", {}, effectName(x.effect)), found.has(x.effect) ? el("span", { class: "badge found-badge" }, "found") : null),
  el("td", { class: "mono small" }, paramsText(x.params), isNum(x.n_params) ? el("div", { class: "muted" }, `${x.n_params} parameter${x.n_params === 1 ? "" : "s"}`) : null),
  el("td", { class: "num", dataset: { field: "gap_before" } }, fmtNum(x.gap_before, 4)),
  el("td", { class: "num", dataset: { field: "gap_after" } }, fmtNum(x.gap_after, 4)),
  el("td", { class: "num", dataset: { field: "shrink" } }, pct(x.shrink)),
  el("td", { class: "num", dataset: { field: "excess" } }, `${fmtNum(x.excess_before, 3)} → ${fmtNum(x.excess_after, 3)}`),
  el("td", { class: "num", dataset: { field: "score" }, title: x.held_out === false ? "not checked on held-out data" : "held-out excess plus the parameter penalty" },
    isNum(x.score) ? fmtNum(x.score, 3) : "not held out"),
  el("td", { class: "small" }, (x.evidence || []).length ? el("ul", { class: "evidence" }, x.evidence.map((e) => el("li", {}, e))) : "–")));
  return el("div", { class: "panel" },
    el("h2", {}, "Candidate effects, best first"),
    el("table", { class: "data", id: "gap-ranking" },
      el("thead", {}, el("tr", {}, el("th", { class: "num" }, "#"), el("th", {}, "effect"), el("th", {}, "fitted parameters"),
        el("th", { class: "num" }, "gap before"), el("th", { class: "num" }, "gap after"),
        el("th", { class: "num", title: "the share of the held-out excess over the noise floor the effect closes" }, "shrink"),
        el("th", { class: "num", title: "residual energy over the noise floor's, minus 1" }, "excess"),
        el("th", { class: "num", title: "lower is better" }, "score"), el("th", {}, "evidence"))),
      el("tbody", {}, rows)),
    rows.length ? null : el("p", { class: "muted small" }, "no candidate was ranked"),
    el("p", { class: "muted small" }, `${r.units && r.units.gap ? `Gap: ${r.units.gap}. ` : ""}Noise floor ${fmtNum(r.noise_floor, 3)} in the same unit.`));
}

// ---------------------------------------------------------------- signals

function destroySignals() {
  if (signalsPlot) { signalsPlot.destroy(); signalsPlot = null; }
}

function signalsWidth() {
  const box = $("#gap-signals");
  return Math.max(320, ((box && box.clientWidth) || 900) - 4);
}

function drawSignals(sig, r) {
  const box = $("#gap-signals");
  destroySignals();
  const t = Array.isArray(sig?.t_s) ? sig.t_s : [];
  const col = (k) => (Array.isArray(sig?.[k]) ? sig[k].map((v) => (isNum(v) ? v : null)) : t.map(() => null));
  const names = [["measured", "measured", "--c-meas"], ["twin", "twin", "--c-pred"], ["twin_plus_effect", plusFix(r), "--c-res"]];
  const present = names.filter(([k]) => Array.isArray(sig?.[k]));
  box.dataset.points = String(t.length);
  box.dataset.series = present.map(([k]) => k).join(",");
  box.dataset.axis = sig?.axis || "";
  if (!t.length || !present.length) { box.replaceChildren(el("p", { class: "muted small" }, "no signals in this result")); return; }
  box.replaceChildren();
  const fmt = (u, v) => (v == null ? "–" : fmtNum(v, 4));
  const axesStyle = { stroke: cssVar("--axis"), grid: { stroke: cssVar("--grid") }, ticks: { stroke: cssVar("--grid") } };
  signalsPlot = new uPlot({
    title: `${sig.axis || "?"}: measured, twin${fixName(r) ? ` and twin + ${fixName(r)}` : ""} (${String(sig.axis || "").startsWith("g") ? "rad/s" : "m/s²"}, sensor axes)`,
    width: signalsWidth(), height: 300,
    legend: { live: true },
    cursor: { drag: { x: true, y: false } },
    scales: { x: { time: false }, y: { auto: true } },
    axes: [{ ...axesStyle, label: "t (s)" },
      { ...axesStyle, size: axisSize, values: (u, vals) => vals.map((v) => (v == null ? "" : fmtNum(v, 3))) }],
    // twin + effect dashed: where the effect changes nothing it lies on the twin's line
    series: [{ label: "t (s)", value: (u, v) => (v == null ? "–" : v.toFixed(3)) },
      ...present.map(([k, label, c], i) => ({ label, stroke: cssVar(c), width: i === 0 ? 1.4 : 1.2, value: fmt,
        dash: k === "twin_plus_effect" ? [6, 4] : undefined }))],
  }, [t, ...present.map(([k]) => col(k))], box);
  signalsPlot.root.dataset.plot = "gap-signals";
  if (sig.note) box.append(el("p", { class: "muted small" }, sig.note));
}

// ---------------------------------------------------------------- the rest

function smallTable(id, head, rows) {
  return el("table", { class: "data small", id }, el("thead", {}, el("tr", {}, head.map((h) => el("th", { class: h.num ? "num" : undefined }, h.label || h)))),
    el("tbody", {}, rows));
}

function detailsPanel(r) {
  const segs = (r.segments || []).map((s) => el("tr", { dataset: { kind: s.kind } },
    el("td", {}, s.label), el("td", {}, s.kind), el("td", { class: "num" }, `${fmtFixed(s.t0_s, 1)}–${fmtFixed(s.t1_s, 1)}`), el("td", { class: "num" }, pct(s.share))));
  const steps = (r.steps || []).map((s) => el("tr", {},
    el("td", { class: "num" }, String(s.actuator)), el("td", { class: "num" }, fmtNum(s.f_hz, 4)), el("td", { class: "num" }, fmtNum(s.amplitude_N, 4)),
    el("td", { class: "num" }, fmtFixed(s.t0_s, 1)), el("td", { class: "num" }, fmtNum(s.mismatch, 3)), el("td", { class: "num" }, fmtNum(s.z, 3))));
  const conds = Object.entries(r.conditions || {}).filter(([, list]) => Array.isArray(list) && list.length).map(([name, list]) => el("div", {}, el("h3", {}, `by ${effectName(name)}`),
    smallTable(null, ["", { label: "share of the gap", num: true }, { label: "time (s)", num: true }], (list || []).map((c) => el("tr", {},
      el("td", {}, c.label), el("td", { class: "num" }, pct(c.share)), el("td", { class: "num muted" }, fmtNum(c.seconds, 3)))))));
  const parts = [];
  if (segs.length) parts.push(el("div", {}, el("h3", {}, "Segments"), smallTable("gap-segments", ["segment", "kind", { label: "t (s)", num: true }, { label: "share", num: true }], segs)));
  if (steps.length) parts.push(el("div", {}, el("h3", {}, "Stepped-sine steps"), smallTable("gap-steps",
    [{ label: "act.", num: true }, { label: "f (Hz)", num: true }, { label: "amplitude (N)", num: true }, { label: "t0 (s)", num: true }, { label: "mismatch", num: true }, { label: "z", num: true }], steps)));
  parts.push(...conds);
  if (!parts.length) return null;
  return el("div", { class: "panel" }, el("h2", {}, "Where in the record, under which conditions"), el("div", { class: "cols" }, parts));
}

function verdictPanel(r) {
  const found = r.found || [];
  const srv = r.server || {};
  const meta = [
    ["source", r.source || "–"], ["car", r.car || "–"],
    ["duration", isNum(r.duration_s) ? `${r.duration_s.toFixed(1)} s at ${fmtNum(r.fs_hz)} Hz` : "–"],
    ["parameter version", srv.params_version ?? "–"],
    ["took", isNum(r.elapsed_s) ? `${r.elapsed_s.toFixed(1)} s` : "–"],
    ["finished", srv.finished_utc ? `${fmtUtc(srv.finished_utc)} UTC` : "–"],
  ];
  return el("div", { class: "panel gap-verdict", id: "gap-verdict", dataset: { verdict: r.verdict || "" } },
    el("div", { class: "verdict-line" },
      el("span", { class: "muted" }, "verdict"),
      el("span", { class: "verdict-name", dataset: { verdict: r.verdict || "" } }, effectName(r.verdict)),
      found.length > 1 ? el("span", { class: "small muted" }, `found one after the other: ${found.map(effectName).join(" → ")}`) : null),
    el("p", { class: "verdict-text", id: "gap-description" }, r.description || ""),
    missingTable(r.missing),
    el("dl", { class: "kv small" }, meta.flatMap(([k, v]) => [el("dt", {}, k), el("dd", {}, String(v))])));
}

// the black box of an "unexplained" verdict: what is missing, pole by pole
function missingTable(m) {
  if (!m || !(m.poles || []).length) return null;
  return el("div", { id: "gap-missing" }, el("h3", {}, "What is missing (a linear model of the residual)"),
    smallTable("gap-missing-poles", [{ label: "f (Hz)", num: true }, { label: "zeta", num: true }, "driven by", "seen on", { label: "share", num: true }],
      m.poles.map((p) => el("tr", {}, el("td", { class: "num" }, fmtNum(p.f_hz, 4)), el("td", { class: "num" }, fmtNum(p.zeta, 3)),
        el("td", {}, p.input), el("td", {}, [p.axis, ...(p.also_on || [])].join(", ")), el("td", { class: "num" }, pct(p.share))))));
}

export function renderGap(r) {
  result = r;
  destroySignals();
  const out = $("#gap-result");
  const sigPanel = el("div", { class: "panel" }, el("h2", {}, "Signals"),
    el("div", { id: "gap-signals", class: "gap-signals", dataset: { points: "0" } }));
  out.replaceChildren(verdictPanel(r),
    el("div", { class: "split" }, mapPanel(r), figuresPanel(r)),
    rankingPanel(r), sigPanel, detailsPanel(r));
  out.dataset.state = "result";
  out.dataset.verdict = r.verdict || "";
  drawSignals(r.signals, r);
}

function setRunning(on, label) {
  running = on;
  $("#gap-run").disabled = on;
  const pill = $("#gap-status");
  clearInterval(tick);
  if (on) {
    const t0 = performance.now();
    pill.dataset.state = "warn";
    const show = () => { pill.textContent = `diagnosing ${label}: ${((performance.now() - t0) / 1000).toFixed(0)} s`; };
    show();
    tick = setInterval(show, 1000);
  }
}

async function run(label, body) {
  if (running) return;
  const err = $("#gap-error");
  clearMsg(err);
  const out = $("#gap-result");
  out.style.opacity = "0.5";
  setRunning(true, label);
  const pill = $("#gap-status");
  try {
    const r = await api("POST", "/api/gap", { json: body });
    renderGap(r);
    pill.dataset.state = "ok";
    pill.textContent = `done: ${label}`;
  } catch (e) {
    pill.dataset.state = "bad";
    pill.textContent = e && e.status === 409 ? "busy" : "refused";
    out.dataset.state = out.dataset.state === "result" ? "result" : "error";
    showError(err, e, `${label}: `);
  } finally {
    out.style.opacity = "";
    setRunning(false);
  }
}

export function diagnoseRecording(name) {
  const sel = $("#gap-recording");
  if (sel && Array.from(sel.options).some((o) => o.value === name)) sel.value = name;
  const radio = $("input[name=gap-source][value=recording]");
  if (radio) { radio.checked = true; syncSource(); }
  return run(`recording ${name}`, { recording: name });
}

function submit(ev) {
  ev.preventDefault();
  const err = $("#gap-error");
  const src = $("input[name=gap-source]:checked").value;
  if (src === "recording") {
    const name = $("#gap-recording").value;
    if (!name) { showError(err, new Error("no recording chosen (upload one under Recordings)")); return; }
    return diagnoseRecording(name);
  }
  const car = $("#gap-car").value || selectedCar();
  const w = Number($("#gap-window").value);
  if (!car) { showError(err, new Error("no car: wait until the car list shows one")); return; }
  if (!isNum(w) || w <= 0) { showError(err, new Error("window: give a positive number of seconds")); return; }
  return run(`live ${car}, last ${w} s`, { live: { car, window_s: w } });
}

function syncSource() {
  const live = $("input[name=gap-source]:checked").value === "live";
  for (const n of $$("#gap-form .gap-live")) n.hidden = !live;
  for (const n of $$("#gap-form .gap-rec")) n.hidden = live;
}

/** On opening the tab: the server's last diagnosis, or the one running now. */
async function refreshFromServer() {
  if (running) return;
  try {
    const s = await get("/api/gap/status");
    const pill = $("#gap-status");
    if (s.running) {
      pill.dataset.state = "warn";
      pill.textContent = `a diagnosis is running (${s.request && s.request.recording ? s.request.recording : "live"}, ${fmtFixed(s.elapsed_s, 0)} s)`;
    } else if (pill.dataset.state === "warn") {
      pill.dataset.state = "idle";
      pill.textContent = "idle";
    }
    if (!result && s.last) renderGap(await get("/api/gap/last"));
  } catch (e) { /* the status is a courtesy; a failing server shows in the top bar */ }
}

export function initGap() {
  $("#gap-form").addEventListener("submit", submit);
  for (const r of $$("input[name=gap-source]")) r.addEventListener("change", syncSource);
  syncSource();
  const ro = new ResizeObserver(() => {
    const box = $("#gap-signals");
    if (signalsPlot && box && box.clientWidth && Math.abs(signalsPlot.width - signalsWidth()) > 2) signalsPlot.setSize({ width: signalsWidth(), height: 300 });
  });
  ro.observe($("#gap-result"));
  on("tab", (tab) => { if (tab === "gap") refreshFromServer(); });
}

// for a console or a test: the result shown and the signals plot
window.twinGap = { get result() { return result; }, get plot() { return signalsPlot; }, render: renderGap };
