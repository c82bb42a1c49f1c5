// Identification runs: start (POST /api/ident/runs), follow (GET .../{id}, step k of n),
// abort (DELETE), Bode plot of measured vs fitted response (log frequency axis; the
// measured phase unwrapped by the core, result.responses[].phase_rad; the coherence
// gamma^2 of every step, result.responses[].coherence, in its own panel), adopt the fit
// as a new parameter version (POST adopt_url).

import { api, get, on, emit } from "./api.js";
import { selectedCar } from "./cars.js";
import { axisSize, $, $$, el, fmtNum, fmtUtc, fmtValue, isNum, showError, showOk, clearMsg, cssVar, parseNumberList, toast } from "./util.js";

const ACTIVE = new Set(["queued", "running", "fitting"]);
const CHANNELS = ["ax", "ay", "az"];
let current = null;      // the run object shown
let pollTimer = null;
let magPlot = null;
let phasePlot = null;
let cohPlot = null;
let currentTab = null;
let runsTimer = null;

// ---------------------------------------------------------------- Bode data

function magPhase(pairs) {
  const mag = [], ph = [];
  for (const p of pairs || []) {
    if (!Array.isArray(p) || !isNum(p[0]) || !isNum(p[1])) { mag.push(null); ph.push(null); continue; }
    mag.push(Math.hypot(p[0], p[1]));
    ph.push((Math.atan2(p[1], p[0]) * 180) / Math.PI);
  }
  return { mag, ph };
}

function unwrap(ph) {
  const out = [];
  let off = 0, prev = null;
  for (const v of ph) {
    if (v === null) { out.push(null); continue; }
    if (prev !== null) {
      const d = v + off - prev;
      if (d > 180) off -= 360 * Math.round(d / 360);
      else if (d < -180) off -= 360 * Math.round(d / 360);
    }
    const w = v + off;
    out.push(w);
    prev = w;
  }
  // start within (-180, 180]
  const first = out.find((x) => x !== null);
  if (first !== undefined && (first > 180 || first <= -180)) {
    const k = 360 * Math.round(first / 360);
    return out.map((x) => (x === null ? null : x - k));
  }
  return out;
}

function interp(xs, ys, x) {
  let lo = -1;
  for (let i = 0; i < xs.length; i++) { if (ys[i] === null) continue; if (xs[i] <= x) lo = i; else { if (lo < 0) return ys[i]; const t = (x - xs[lo]) / (xs[i] - xs[lo]); return ys[lo] + t * (ys[i] - ys[lo]); } }
  return lo >= 0 ? ys[lo] : null;
}

/** The measured phase in degrees: the core's unwrapped phase_rad (one way to unwrap);
 * a result without it (an older run) is unwrapped here. */
function measuredPhase(resp, ch, ph) {
  const rad = resp?.phase_rad?.[ch];
  if (!Array.isArray(rad)) return unwrap(ph);
  return rad.map((v) => (isNum(v) ? (v * 180) / Math.PI : null));
}

/** The fitted curve moved by whole turns onto the measured phase at its first step (an
 * unwrapped phase is defined up to multiples of 360 degrees). */
function alignFitted(fFit, phFit, fMeas, phMeas) {
  const i = (phMeas || []).findIndex((v) => v !== null);
  if (i < 0) return phFit;
  const ref = interp(fFit, phFit, fMeas[i]);
  if (ref === null) return phFit;
  const k = 360 * Math.round((phMeas[i] - ref) / 360);
  return phFit.map((v) => (v === null ? null : v + k));
}

function coherenceOf(resp, ch) {
  const c = resp?.coherence?.[ch];
  return Array.isArray(c) ? c.map((v) => (isNum(v) ? v : null)) : null;
}

/** Series with their own x onto one x (the union), missing points null. */
function join(seriesList) {
  const xsSet = new Set();
  for (const s of seriesList) for (const x of s.x) if (isNum(x) && x > 0) xsSet.add(x);
  const xs = Array.from(xsSet).sort((a, b) => a - b);
  const index = new Map(xs.map((x, i) => [x, i]));
  const cols = seriesList.map((s) => {
    const col = new Array(xs.length).fill(null);
    s.x.forEach((x, i) => { if (index.has(x)) col[index.get(x)] = s.y[i] ?? null; });
    return col;
  });
  return [xs, ...cols];
}

function byActuator(list, act) {
  return (list || []).find((r) => String(r.actuator) === String(act)) || null;
}

function actuatorsOf(result) {
  const acts = new Set();
  for (const r of result?.responses || []) acts.add(String(r.actuator));
  for (const r of result?.fitted || []) acts.add(String(r.actuator));
  return Array.from(acts);
}

function stderrFor(resp, ch) {
  const s = resp?.stderr;
  if (!s) return null;
  const v = s[ch];
  return Array.isArray(v) ? v : null;
}

/** Log-axis labels at 1, 2 and 5 of each decade, only at the decades when the axis
 * spans more than two and a half of them. */ 
function logTicks(u, vals, axisIdx) {
  const sc = u.scales[u.axes[axisIdx].scale];
  const decades = sc && sc.min > 0 && sc.max > 0 ? Math.log10(sc.max / sc.min) : 1;
  const keep = decades > 2.5 ? [1] : [1, 2, 5];
  return vals.map((x) => {
    if (x == null || x <= 0) return "";
    const m = Math.round(x / 10 ** Math.floor(Math.log10(x) + 1e-9));
    return keep.includes(m) ? fmtNum(x, 2) : "";
  });
}

/** The frequency axis spans the data, not whole decades (uPlot would widen a single
 * point to several decades). */
function fRange(min, max) {
  if (!(min > 0) || !(max > 0)) return [1, 30];
  let lo = min / 1.08, hi = max * 1.08;
  if (hi / lo < 3) { // one or two close steps: a factor of 4 around them
    const c = Math.sqrt(min * max);
    lo = c / 2; hi = c * 2;
  }
  return [lo, hi];
}

function destroyBode() {
  if (magPlot) { magPlot.destroy(); magPlot = null; }
  if (phasePlot) { phasePlot.destroy(); phasePlot = null; }
  if (cohPlot) { cohPlot.destroy(); cohPlot = null; }
}


function bodeWidth() {
  const box = $("#ident-bode-mag");
  return Math.max(320, (box.clientWidth || 560) - 4);
}

function renderBode(result, act) {
  const box = $("#ident-bode");
  destroyBode();
  const meas = byActuator(result.responses, act);
  const fit = byActuator(result.fitted, act);
  const colors = { ax: cssVar("--c-ax"), ay: cssVar("--c-ay"), az: cssVar("--c-az") };
  const magSeries = [], phSeries = [], specs = [], cohSeries = [], cohSpecs = [];
  let measuredSeries = 0, fittedSeries = 0, measuredPoints = 0, fittedPoints = 0, coherencePoints = 0;
  const measPh = {};
  for (const ch of CHANNELS) {
    if (meas && Array.isArray(meas[ch])) measPh[ch] = measuredPhase(meas, ch, magPhase(meas[ch]).ph);
  }
  for (const ch of CHANNELS) {
    if (fit && Array.isArray(fit[ch])) {
      const { mag, ph } = magPhase(fit[ch]);
      magSeries.push({ x: fit.f_hz, y: mag });
      phSeries.push({ x: fit.f_hz, y: alignFitted(fit.f_hz, unwrap(ph), meas?.f_hz, measPh[ch]) });
      specs.push({ kind: "fitted", ch });
      fittedSeries++; fittedPoints += mag.filter((v) => v !== null).length;
    }
  }
  for (const ch of CHANNELS) {
    if (meas && Array.isArray(meas[ch])) {
      const { mag } = magPhase(meas[ch]);
      magSeries.push({ x: meas.f_hz, y: mag });
      phSeries.push({ x: meas.f_hz, y: measPh[ch] });
      specs.push({ kind: "measured", ch, se: stderrFor(meas, ch), f: meas.f_hz });
      measuredSeries++; measuredPoints += mag.filter((v) => v !== null).length;
      const coh = coherenceOf(meas, ch);
      if (coh) {
        cohSeries.push({ x: meas.f_hz, y: coh });
        cohSpecs.push({ kind: "coherence", ch });
        coherencePoints += coh.filter((v) => v !== null).length;
      }
    }
  }
  box.dataset.measuredSeries = String(measuredSeries);
  box.dataset.fittedSeries = String(fittedSeries);
  box.dataset.measuredPoints = String(measuredPoints);
  box.dataset.fittedPoints = String(fittedPoints);
  box.dataset.coherencePoints = String(coherencePoints);
  box.dataset.phaseSource = meas && meas.phase_rad ? "core" : "browser";
  box.dataset.series = specs.map((s) => `${s.kind}:${s.ch}`).join(",");
  box.dataset.actuator = String(act ?? "");
  if (!specs.length) return;

  const magData = join(magSeries);
  const phData = join(phSeries);
  const xs = magData[0];
  const xRange = fRange(xs[0], xs[xs.length - 1]);
  const uSeries = (valueFmt) => specs.map((s) => {
    const base = { label: `${s.kind} ${s.ch}`, stroke: colors[s.ch], scale: "y" };
    if (s.kind === "fitted") return { ...base, width: 1.6, spanGaps: true, points: { show: false }, value: valueFmt(s) };
    return { ...base, width: 0, paths: () => null, spanGaps: false, points: { show: true, size: 7, stroke: colors[s.ch], fill: colors[s.ch] }, value: valueFmt(s) };
  });
  const axesStyle = { stroke: cssVar("--axis"), grid: { stroke: cssVar("--grid") }, ticks: { stroke: cssVar("--grid") } };
  const allSplits = (u, splits) => splits; // labels are thinned by logTicks, not by uPlot
  const xAxis = { ...axesStyle, label: "f (Hz)", values: logTicks, filter: allSplits };
  const seFmt = (s) => (u, v, si, di) => {
    if (v == null) return "–";
    if (s.kind === "measured" && s.se && di != null) {
      const i = s.f.indexOf(xs[di]);
      const se = i >= 0 ? s.se[i] : null;
      if (isNum(se)) return `${fmtNum(v, 3)} ± ${fmtNum(se, 2)}`;
    }
    return fmtNum(v, 3);
  };
  const common = (title, height) => ({
    title, width: bodeWidth(), height,
    cursor: { sync: { key: "bode" }, drag: { x: true, y: false } },
    legend: { live: true },
  });
  magPlot = new uPlot({
    ...common(`|G| (m/s²)/N, actuator ${act}`, 300),
    scales: { x: { time: false, distr: 3, log: 10, range: xRange, auto: false }, y: { distr: 3, log: 10 } },
    axes: [xAxis, { ...axesStyle, size: axisSize, values: logTicks, filter: allSplits }],
    series: [{ label: "f (Hz)", value: (u, v) => (v == null ? "–" : fmtNum(v, 4)) }, ...uSeries(seFmt)],
  }, magData, $("#ident-bode-mag"));
  phasePlot = new uPlot({
    ...common(`phase (°), actuator ${act}`, 300),
    scales: { x: { time: false, distr: 3, log: 10, range: xRange, auto: false }, y: { auto: true } },
    axes: [xAxis, { ...axesStyle, size: axisSize, values: (u, v) => v.map((x) => (x == null ? "" : x.toFixed(0))) }],
    series: [{ label: "f (Hz)", value: (u, v) => (v == null ? "–" : fmtNum(v, 4)) }, ...uSeries(() => (u, v) => (v == null ? "–" : v.toFixed(1)))],
  }, phData, $("#ident-bode-phase"));
  magPlot.root.dataset.plot = "bode-magnitude";
  phasePlot.root.dataset.plot = "bode-phase";
  if (!cohSpecs.length) return;
  // gamma^2 of each step (0..1): points joined, so a dip between steps reads as one
  const cohData = join(cohSeries);
  cohPlot = new uPlot({
    ...common(`coherence γ² (–), actuator ${act}`, 160),
    scales: { x: { time: false, distr: 3, log: 10, range: xRange, auto: false }, y: { auto: false, range: [0, 1.02] } },
    axes: [xAxis, { ...axesStyle, size: axisSize, values: (u, v) => v.map((x) => (x == null ? "" : x.toFixed(1))) }],
    series: [{ label: "f (Hz)", value: (u, v) => (v == null ? "–" : fmtNum(v, 4)) },
      ...cohSpecs.map((s) => ({ label: `γ² ${s.ch}`, stroke: colors[s.ch], scale: "y", width: 1, spanGaps: true,
        points: { show: true, size: 6, stroke: colors[s.ch], fill: colors[s.ch] }, value: (u, v) => (v == null ? "–" : v.toFixed(3)) }))],
  }, cohData, $("#ident-bode-coh"));
  cohPlot.root.dataset.plot = "bode-coherence";
}

// ---------------------------------------------------------------- fit tables

const UNITS = { c: "N m/rad", d: "N m s/rad" };

/** What "adopt" would write, beside the set in force (GET /api/params). */
async function adoptPreview(values, box) {
  if (!values || !Object.keys(values).length) return;
  let now = new Map();
  try {
    const set = await get("/api/params");
    now = new Map((set.values || []).map((x) => [x.key, x.value]));
    box.dataset.version = String(set.version);
  } catch (e) { /* shown without the comparison */ }
  const change = (a, b) => {
    const xs = Array.isArray(a) ? a : [a], ys = Array.isArray(b) ? b : [b];
    if (xs.length !== ys.length || !xs.every(isNum) || !ys.every(isNum)) return "";
    return xs.map((x, i) => (x ? `${((ys[i] - x) / Math.abs(x) * 100).toFixed(1).replace(/^-(0\.0)$/, "$1")} %` : "–")).join(", ");
  };
  box.replaceChildren(el("h3", {}, "Adopt would set"),
    el("table", { class: "data small" },
      el("thead", {}, el("tr", {}, el("th", {}, "key"), el("th", {}, "in force"), el("th", {}, "fitted"), el("th", {}, "change"))),
      el("tbody", {}, Object.entries(values).map(([k, v]) => el("tr", {},
        el("td", { class: "key" }, k), el("td", { class: "value" }, now.has(k) ? fmtValue(now.get(k)) : "–"),
        el("td", { class: "value" }, fmtValue(v)), el("td", { class: "small" }, now.has(k) ? change(now.get(k), v) : ""))))));
}

function fitTables(fit, adoptable) {
  const box = $("#ident-fit");
  if (!fit) { box.replaceChildren(); return; }
  const params = fit.params || {};
  const ci = fit.ci95 || {};
  const rows = Object.keys(params).map((k) => el("tr", { dataset: { param: k } },
    el("td", { class: "key" }, k),
    el("td", { class: "num" }, fmtNum(params[k], 5)),
    el("td", { class: "num muted" }, Array.isArray(ci[k]) ? `${fmtNum(ci[k][0], 4)} … ${fmtNum(ci[k][1], 4)}` : "–"),
    el("td", { class: "muted small" }, UNITS[k[0]] || "")));
  const modes = (fit.modes || []).map((m, i) => el("tr", {},
    el("td", {}, String(i + 1)), el("td", { class: "num" }, fmtNum(m.f_hz, 4)), el("td", { class: "num" }, fmtNum(m.zeta, 3))));
  const warn = (fit.warnings || []).length
    ? el("ul", { class: "warning-list small" }, fit.warnings.map((w) => el("li", {}, w))) : null;
  box.replaceChildren(
    el("div", {}, el("h3", {}, "Fitted parameters (eq. 5)"),
      el("table", { class: "data small", id: "ident-fit-params" },
        el("thead", {}, el("tr", {}, el("th", {}, "name"), el("th", { class: "num" }, "value"), el("th", { class: "num" }, "95 % interval"), el("th", {}, "unit"))),
        el("tbody", {}, rows))),
    el("div", {}, el("h3", {}, "Modes of the fit"),
      el("table", { class: "data small" },
        el("thead", {}, el("tr", {}, el("th", {}, "#"), el("th", { class: "num" }, "f (Hz)"), el("th", { class: "num" }, "ζ"))),
        el("tbody", {}, modes)),
      el("p", { class: "small muted" },
        `χ²/dof ${fmtNum(fit.chi2_per_dof, 3)} (dof ${fit.dof ?? "–"})${fit.covariance_scaled ? ", intervals scaled by χ²" : ""}${fit.tied ? `, tied: ${fit.tied}` : ""}`),
      warn));
  if (adoptable) {
    const prev = el("div", { id: "ident-adopt-preview" });
    box.append(prev);
    adoptPreview(adoptable, prev);
  }
}

// ---------------------------------------------------------------- run view

function setStatusPill(run) {
  const pill = $("#ident-status");
  pill.dataset.status = run.status || "";
  pill.textContent = run.status || "?";
  $("#ident-run-panel").dataset.status = run.status || "";
}

function renderProgress(run) {
  const p = run.progress || {};
  const bar = $("#ident-progress");
  const text = $("#ident-progress-text");
  if (isNum(p.of) && p.of > 0) {
    bar.max = p.of;
    bar.value = run.status === "done" ? p.of : Math.min(p.step ?? 0, p.of);
  } else if (run.status === "done") { bar.max = 1; bar.value = 1; } else { bar.removeAttribute("value"); }
  let t;
  if (run.status === "queued") t = "queued";
  else if (run.status === "running") {
    t = `step ${p.step ?? "?"} of ${p.of ?? "?"}${isNum(p.f_hz) ? ` at ${fmtNum(p.f_hz, 4)} Hz` : ""}` +
      `${p.actuator != null ? `, actuator ${p.actuator}` : ""}${p.stage ? ` (${p.stage})` : ""}`;
  }
  else if (run.status === "fitting") t = `all ${p.of ?? ""} steps measured; fitting the model`;
  else if (run.status === "done") t = `done${run.finished_utc ? ` at ${fmtUtc(run.finished_utc)} UTC` : ""}`;
  else t = run.status;
  text.textContent = t;
  text.dataset.step = String(p.step ?? "");
  text.dataset.of = String(p.of ?? "");
}

function renderRun(run) {
  const prevId = current && current.id;
  current = run;
  $("#ident-run-panel").hidden = false;
  $("#ident-run-id").textContent = `${run.id} · ${run.car || ""} · ${run.source || ""} · actuator ${run.actuator ?? ""}`;
  $("#ident-run-panel").dataset.runId = run.id;
  setStatusPill(run);
  renderProgress(run);
  const active = ACTIVE.has(run.status);
  $("#ident-abort").disabled = !active;
  const adoptable = run.status === "done" && run.result && run.result.adopt_url;
  $("#ident-adopt").disabled = !adoptable;
  // the server refuses an unusable fit unless forced: say why, and offer to force it
  const unusable = adoptable && run.result.usable === false;
  const why = $("#ident-unusable");
  why.hidden = !unusable;
  why.replaceChildren(...(unusable ? [el("strong", {}, "fit not usable: "),
    el("ul", { class: "warning-list small" }, (run.result.unusable_reasons || []).map((r) => el("li", {}, r)))] : []));
  $("#ident-adopt").textContent = unusable ? "Adopt anyway" : "Adopt fitted parameters";
  $("#ident-adopt").classList.toggle("danger", !!unusable);
  $("#ident-adopt").classList.toggle("primary", !unusable);
  const errBox = $("#ident-run-error");
  if (run.error) showError(errBox, new Error(run.error), `${run.status}: `); else clearMsg(errBox);
  if (prevId !== run.id) clearMsg($("#ident-adopt-result"));
  if (run.result) {
    const acts = actuatorsOf(run.result);
    const sel = $("#ident-bode-actuator");
    const keep = sel.value;
    if (Array.from(sel.options).map((o) => o.value).join() !== acts.join()) {
      sel.replaceChildren(...acts.map((a) => el("option", { value: a }, a)));
    }
    sel.value = acts.includes(keep) ? keep : acts[0];
    sel.closest(".bode-controls").hidden = false;
    if ($("#ident-bode").dataset.renderedFor !== `${run.id}/${sel.value}`) {
      renderBode(run.result, sel.value);
      $("#ident-bode").dataset.renderedFor = `${run.id}/${sel.value}`;
      fitTables(run.result.fit, run.result.adoptable_values);
    }
  } else {
    destroyBode();
    const b = $("#ident-bode");
    Object.assign(b.dataset, { measuredSeries: "0", fittedSeries: "0", measuredPoints: "0", fittedPoints: "0", coherencePoints: "0", series: "", renderedFor: "" });
    $(".bode-controls").hidden = true;
    fitTables(null);
  }
  markSelectedRun();
}

async function poll() {
  clearTimeout(pollTimer);
  if (!current) return;
  const id = current.id;
  try {
    const run = await get(`/api/ident/runs/${encodeURIComponent(id)}`);
    if (!current || current.id !== id) return;
    renderRun(run);
    if (ACTIVE.has(run.status)) pollTimer = setTimeout(poll, 1000);
    else refreshRuns();
  } catch (e) {
    showError($("#ident-run-error"), e, "following the run: ");
    pollTimer = setTimeout(poll, 3000);
  }
}

export async function openRun(id) {
  clearTimeout(pollTimer);
  current = { id };
  try {
    const run = await get(`/api/ident/runs/${encodeURIComponent(id)}`);
    renderRun(run);
    if (ACTIVE.has(run.status)) pollTimer = setTimeout(poll, 1000);
  } catch (e) {
    showError($("#ident-runs-error"), e);
  }
}

function markSelectedRun() {
  for (const tr of $$("#ident-runs tbody tr")) tr.setAttribute("aria-selected", String(current && tr.dataset.runId === current.id));
}

async function refreshRuns() {
  try {
    const runs = await get("/api/ident/runs");
    clearMsg($("#ident-runs-error"));
    const list = (Array.isArray(runs) ? runs : []).slice().reverse();
    $("#ident-runs tbody").replaceChildren(...list.map((r) => {
      const tr = el("tr", { class: "clickable", dataset: { runId: r.id, status: r.status } },
        el("td", {}, r.id), el("td", {}, r.car || ""), el("td", {}, r.source || ""), el("td", {}, String(r.actuator ?? "")),
        el("td", {}, el("span", { class: "pill", dataset: { status: r.status } }, r.status)),
        el("td", {}, fmtUtc(r.started_utc)));
      tr.addEventListener("click", () => openRun(r.id));
      return tr;
    }));
    markSelectedRun();
    // after a reload: follow a run that is still going
    if (!current) {
      const active = list.find((r) => ACTIVE.has(r.status));
      if (active) openRun(active.id);
    }
  } catch (e) {
    showError($("#ident-runs-error"), e, "runs: ");
  }
}

// ---------------------------------------------------------------- form

function body() {
  const car = $("#ident-car").value || selectedCar();
  if (!car) throw new Error("no car: wait until the car list shows one");
  const amplitude = Number($("#ident-amplitude").value);
  if ($("#ident-source").value === "live" && (!isNum(amplitude) || amplitude <= 0)) throw new Error("amplitude: give a positive force in N");
  const b = { car, actuator: $("#ident-actuator").value, source: $("#ident-source").value };
  if (b.source === "recording") {
    // a recording brings its own steps: no frequencies, no amplitude
    const r = $("#ident-recording").value;
    if (!r) throw new Error("no recording chosen (upload one under Recordings)");
    b.recording = r;
    return b;
  }
  b.amplitude_N = amplitude;
  const mode = $("input[name=ident-fmode]:checked").value;
  if (mode === "plan") {
    const plan = { f_start_hz: Number($("#ident-f-start").value), f_stop_hz: Number($("#ident-f-stop").value), f_step_hz: Number($("#ident-f-step").value) };
    for (const [k, v] of Object.entries(plan)) if (!isNum(v) || v <= 0) throw new Error(`${k}: give a positive number`);
    if (plan.f_stop_hz < plan.f_start_hz) throw new Error("plan: stop below start");
    b.plan = plan;
  } else {
    b.frequencies_hz = parseNumberList($("#ident-frequencies").value);
  }
  return b;
}

async function start(ev) {
  ev.preventDefault();
  const err = $("#ident-error");
  clearMsg(err);
  let b;
  try { b = body(); } catch (e) { showError(err, e); return; }
  const btn = $("#ident-start");
  btn.disabled = true;
  try {
    const run = await api("POST", "/api/ident/runs", { json: b });
    renderRun(run);
    pollTimer = setTimeout(poll, 500);
    refreshRuns();
  } catch (e) {
    showError(err, e, "not started: ");
  } finally {
    btn.disabled = false;
  }
}

async function abort() {
  if (!current) return;
  const btn = $("#ident-abort");
  btn.disabled = true;
  try {
    const run = await api("DELETE", `/api/ident/runs/${encodeURIComponent(current.id)}`);
    if (run && run.id) renderRun(run);
    toast(`run ${current.id}: abort requested, actuators ramp to zero`);
    poll();
  } catch (e) {
    showError($("#ident-run-error"), e, "abort: ");
    btn.disabled = false;
  }
}

async function adopt() {
  if (!current || !current.result || !current.result.adopt_url) return;
  const btn = $("#ident-adopt");
  btn.disabled = true;
  clearMsg($("#ident-adopt-result"));
  try {
    const force = current.result.usable === false;
    const set = await api("POST", current.result.adopt_url, force ? { json: { force: true } } : {});
    showOk($("#ident-adopt-result"), `adopted${set && set.forced ? " (forced)" : ""}: parameter version ${set && set.version != null ? set.version : "?"} is in force` +
      (set && set.note ? ` (${set.note})` : ""));
    $("#ident-adopt-result").dataset.version = String(set?.version ?? "");
    emit("params-changed", set);
  } catch (e) {
    showError($("#ident-run-error"), e, "adopt: ");
  } finally {
    btn.disabled = !(current && current.status === "done");
  }
}

export function initIdent() {
  $("#ident-form").addEventListener("submit", start);
  $("#ident-abort").addEventListener("click", abort);
  $("#ident-adopt").addEventListener("click", adopt);
  for (const r of $$("input[name=ident-fmode]")) r.addEventListener("change", () => {
    const plan = $("input[name=ident-fmode]:checked").value === "plan";
    $("#ident-plan-row").hidden = !plan;
    $("#ident-flist-row").hidden = plan;
  });
  $("#ident-source").addEventListener("change", (ev) => {
    const rec = ev.target.value === "recording";
    $("#ident-recording").hidden = !rec;
    for (const n of $$("#ident-form .live-only")) n.hidden = rec;
  });
  $("#ident-bode-actuator").addEventListener("change", (ev) => {
    if (current && current.result) {
      renderBode(current.result, ev.target.value);
      $("#ident-bode").dataset.renderedFor = `${current.id}/${ev.target.value}`;
    }
  });
  const ro = new ResizeObserver(() => {
    const w = bodeWidth();
    for (const p of [magPlot, phasePlot, cohPlot]) if (p && $("#ident-bode-mag").clientWidth && Math.abs(p.width - w) > 2) p.setSize({ width: w, height: p.height });
  });
  ro.observe($("#ident-bode"));
  on("tab", (tab) => {
    currentTab = tab;
    if (tab === "ident") refreshRuns();
  });
  runsTimer = setInterval(() => { if (currentTab === "ident" && !document.hidden) refreshRuns(); }, 5000);
  refreshRuns();
}
