// Live plots: measured vs predicted cabin acceleration and the residual per axis, from
// the WebSocket /api/stream?car=..; a rolling window that moves with the newest sample.

import { get, on } from "./api.js";
import { selectedCar } from "./cars.js";
import { $, el, cssVar, fmtNum, isNum, axisSize } from "./util.js";

const AXES = ["ax", "ay", "az"];
const KEEP_S = 65; // longest window plus a margin

const buf = { t: [], meas: { ax: [], ay: [], az: [] }, pred: { ax: [], ay: [], az: [] }, res: { ax: [], ay: [], az: [] } };
const plots = { mp: {}, res: {} }; // uPlot instances by axis
const stats = { messages: 0, lastMsgAt: 0, rateWindow: [], dropped: 0, decimation: null };
let windowS = 10;
let paused = false;
let removeGravity = false;
let gravity = null; // g of the set in force (m/s², gravity.g_m_per_s2), from GET /api/params
let ws = null;
let wsCar = null;
let reconnectTimer = null;
let backoffS = 1;
let drawQueued = false;

function clearBuffer() {
  buf.t.length = 0;
  for (const k of ["meas", "pred", "res"]) for (const a of AXES) buf[k][a].length = 0;
}

function num(v) {
  return isNum(v) ? v : null;
}

function append(msg) {
  const t = msg.t_s;
  if (!Array.isArray(t) || !t.length) return;
  const last = buf.t.length ? buf.t[buf.t.length - 1] : -Infinity;
  // the sensor clock went back (emulator restarted, a replay started): start afresh
  if (t[0] < last - 1.0) clearBuffer();
  const newest = buf.t.length ? buf.t[buf.t.length - 1] : -Infinity;
  for (let i = 0; i < t.length; i++) {
    if (!(t[i] > newest)) continue; // repeated or out-of-order block
    buf.t.push(t[i]);
    for (const a of AXES) {
      buf.meas[a].push(num(msg.measured_mps2?.[a]?.[i]));
      buf.pred[a].push(num(msg.predicted_mps2?.[a]?.[i]));
      buf.res[a].push(num(msg.residual_mps2?.[a]?.[i]));
    }
  }
  const tEnd = buf.t[buf.t.length - 1];
  let cut = 0;
  while (cut < buf.t.length && buf.t[cut] < tEnd - KEEP_S) cut++;
  if (cut > 200 || (cut > 0 && buf.t.length > 6000)) {
    buf.t.splice(0, cut);
    for (const k of ["meas", "pred", "res"]) for (const a of AXES) buf[k][a].splice(0, cut);
  }
}

function xRange() {
  const tEnd = buf.t.length ? buf.t[buf.t.length - 1] : windowS;
  return [tEnd - windowS, tEnd];
}

function plotOpts(title, series, width) {
  return {
    width,
    height: 165,
    legend: { live: true },
    cursor: { sync: { key: "live" }, drag: { x: false, y: false } },
    scales: {
      x: { time: false, range: () => xRange() },
      y: { auto: true },
    },
    axes: [
      { stroke: cssVar("--axis"), grid: { stroke: cssVar("--grid") }, ticks: { stroke: cssVar("--grid") },
        // sensor time in s, without thousands separators
        values: (u, vals) => vals.map((v) => (v == null ? "" : String(Number(v.toPrecision(12))))) },
      { stroke: cssVar("--axis"), grid: { stroke: cssVar("--grid") }, ticks: { stroke: cssVar("--grid") }, size: axisSize },
    ],
    series: [{ label: "t (s)", value: (u, v) => (v == null ? "–" : v.toFixed(2)) }, ...series],
  };
}

function cellWidth(cell) {
  return Math.max(260, Math.floor(cell.clientWidth || 400) - 4);
}

function buildPlots() {
  const grid = $("#live-plots");
  for (const a of AXES) {
    const mpCell = el("div", { class: "live-cell", id: `live-cell-mp-${a}` },
      el("div", { class: "cell-title" }, `${a}`, el("span", { class: "muted", id: `live-mp-info-${a}` })));
    const resCell = el("div", { class: "live-cell", id: `live-cell-res-${a}` },
      el("div", { class: "cell-title" }, `${a} residual`, el("span", { class: "muted", id: `live-res-info-${a}` })));
    grid.append(mpCell, resCell);
    const w = cellWidth(mpCell);
    const fmt = (u, v) => (v == null ? "–" : v.toFixed(4));
    plots.mp[a] = new uPlot(plotOpts(a, [
      { label: "measured", stroke: cssVar("--c-meas"), width: 1.2, value: fmt },
      { label: "predicted", stroke: cssVar("--c-pred"), width: 1.2, value: fmt },
    ], w), [[], [], []], mpCell);
    plots.res[a] = new uPlot(plotOpts(a, [
      { label: "residual", stroke: cssVar("--c-res"), width: 1.2, value: fmt },
    ], w), [[], []], resCell);
    plots.mp[a].root.dataset.axis = a;
    plots.mp[a].root.dataset.kind = "measured-predicted";
    plots.res[a].root.dataset.axis = a;
    plots.res[a].root.dataset.kind = "residual";
  }
  const ro = new ResizeObserver(() => {
    for (const a of AXES) {
      for (const kind of ["mp", "res"]) {
        const cell = $(`#live-cell-${kind}-${a}`);
        if (!cell.clientWidth) continue; // tab hidden
        const w = cellWidth(cell);
        if (Math.abs(plots[kind][a].width - w) > 2) plots[kind][a].setSize({ width: w, height: 165 });
      }
    }
  });
  ro.observe(grid);
}

function windowStats(ys, i0) {
  let n = 0, s = 0, s2 = 0;
  for (let i = i0; i < ys.length; i++) {
    const v = ys[i];
    if (v === null) continue;
    n++; s += v; s2 += v * v;
  }
  if (!n) return null;
  const mean = s / n;
  return { mean, rms: Math.sqrt(s2 / n) };
}

function draw() {
  drawQueued = false;
  // nothing to draw while paused or while another tab is shown (drawn again on return)
  if (paused || $("#tab-live").hidden) return;
  const t = buf.t;
  const [t0] = xRange();
  let i0 = 0;
  while (i0 < t.length && t[i0] < t0 - 0.5) i0++;
  const tt = t.slice(i0);
  for (const a of AXES) {
    let m = buf.meas[a].slice(i0);
    let p = buf.pred[a].slice(i0);
    if (removeGravity && gravity !== null && a === "az") {
      m = m.map((v) => (v === null ? null : v - gravity));
      p = p.map((v) => (v === null ? null : v - gravity));
    }
    plots.mp[a].setData([tt, m, p]);
    plots.res[a].setData([tt, buf.res[a].slice(i0)]);
    const i1 = tt.findIndex((x) => x >= t0);
    const st = windowStats(buf.res[a], i0 + Math.max(0, i1));
    $(`#live-res-info-${a}`).textContent = st ? `rms ${fmtNum(st.rms, 3)}, mean ${fmtNum(st.mean, 3)} m/s²` : "";
    const sm = windowStats(m, Math.max(0, i1));
    $(`#live-mp-info-${a}`).textContent = sm ? `measured mean ${fmtNum(sm.mean, 4)} m/s²` : "";
  }
  const grid = $("#live-plots");
  const xs = plots.mp.ax.data[0];
  grid.dataset.lastT = xs.length ? String(xs[xs.length - 1]) : "";
  grid.dataset.points = String(xs.length);
}

function queueDraw() {
  if (drawQueued) return;
  drawQueued = true;
  requestAnimationFrame(draw);
}

function setStatus(state, text) {
  const s = $("#live-stream-status");
  s.dataset.state = state;
  s.textContent = `stream: ${text}`;
}

function updateStats() {
  const now = performance.now();
  stats.rateWindow = stats.rateWindow.filter((x) => now - x < 5000);
  const rate = stats.rateWindow.length / 5;
  const lastT = buf.t.length ? buf.t[buf.t.length - 1] : null;
  const parts = [];
  if (stats.decimation) parts.push(`block means of ${stats.decimation} samples`);
  parts.push(`${rate.toFixed(1)} msg/s`);
  parts.push(`dropped ${stats.dropped}`);
  if (lastT !== null) parts.push(`newest sensor t ${lastT.toFixed(2)} s`);
  $("#live-stream-stats").textContent = parts.join(" · ");
  if (ws && ws.readyState === WebSocket.OPEN) {
    const quiet = now - stats.lastMsgAt;
    if (stats.lastMsgAt && quiet > 3000) setStatus("warn", `no data for ${(quiet / 1000).toFixed(0)} s`);
    else if (stats.lastMsgAt) setStatus("ok", `live, ${wsCar}`);
  }
}

function connect() {
  clearTimeout(reconnectTimer);
  const car = selectedCar();
  if (ws) {
    const old = ws;
    ws = null;
    old.onclose = null;
    old.onerror = null;
    old.onmessage = null;
    try { old.close(); } catch (e) { /* already closed */ }
  }
  if (!car) { setStatus("idle", "no car selected"); return; }
  if (car !== wsCar) { clearBuffer(); stats.dropped = 0; }
  wsCar = car;
  $("#live-car").textContent = car;
  const rate = $("#live-rate").value;
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const url = `${proto}://${location.host}/api/stream?car=${encodeURIComponent(car)}&rate_hz=${encodeURIComponent(rate)}`;
  setStatus("warn", "connecting");
  const sock = new WebSocket(url);
  ws = sock;
  sock.onopen = () => { backoffS = 1; setStatus("ok", `connected, ${car}`); };
  sock.onmessage = (ev) => {
    let msg;
    try {
      msg = JSON.parse(ev.data);
    } catch (e) {
      // Python's json writes NaN / Infinity, which JSON.parse refuses: read them as gaps
      try { msg = JSON.parse(ev.data.replace(/\bNaN\b|-?\bInfinity\b/g, "null")); } catch (e2) { return; }
    }
    if (msg.error || msg.detail) { setStatus("bad", String(msg.error || msg.detail)); return; }
    if (msg.car && msg.car !== wsCar) return;
    stats.messages++;
    stats.lastMsgAt = performance.now();
    stats.rateWindow.push(stats.lastMsgAt);
    if (isNum(msg.dropped)) stats.dropped = msg.dropped;
    if (isNum(msg.decimation)) stats.decimation = msg.decimation;
    append(msg);
    queueDraw();
  };
  sock.onerror = () => { /* onclose follows and reconnects */ };
  sock.onclose = (ev) => {
    if (ws !== sock) return;
    ws = null;
    const why = ev.reason ? `: ${ev.reason}` : "";
    setStatus("bad", `closed (${ev.code}${why}), retry in ${backoffS} s`);
    reconnectTimer = setTimeout(connect, backoffS * 1000);
    backoffS = Math.min(backoffS * 2, 15);
  };
}

/** g of the parameter set in force, what a resting IMU reads on z; unknown: nothing removed. */
async function loadGravity() {
  try {
    const set = await get("/api/params");
    const g = (set.values || []).find((x) => x.key === "gravity.g_m_per_s2");
    gravity = g && isNum(g.value) ? Number(g.value) : null;
  } catch (e) {
    gravity = null;
  }
  $("#live-gravity-g").textContent = gravity === null ? "g (unknown)" : `g = ${fmtNum(gravity, 4)} m/s²`;
  $("#live-gravity").disabled = gravity === null;
  queueDraw();
}

export function initLive() {
  buildPlots();
  $("#live-window").addEventListener("change", (ev) => { windowS = Number(ev.target.value); queueDraw(); });
  $("#live-rate").addEventListener("change", () => { clearBuffer(); connect(); });
  $("#live-gravity").addEventListener("change", (ev) => { removeGravity = ev.target.checked; queueDraw(); });
  const pauseBtn = $("#live-pause");
  pauseBtn.addEventListener("click", () => {
    paused = !paused;
    pauseBtn.setAttribute("aria-pressed", String(paused));
    pauseBtn.textContent = paused ? "Resume" : "Pause";
    if (!paused) queueDraw();
  });
  on("car", () => connect());
  on("tab", (tab) => { if (tab === "live") { queueDraw(); loadGravity(); } });
  on("params-changed", () => loadGravity());
  loadGravity();
  setInterval(updateStats, 1000);
  if (selectedCar()) connect(); else setStatus("idle", "waiting for a car");
}

// for a console or a test: the data the plots show
window.twinLive = { buffer: buf, plots, stats };
