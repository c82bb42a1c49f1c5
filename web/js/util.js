// Small DOM and formatting helpers shared by the panels.

export const $ = (sel, root = document) => root.querySelector(sel);
export const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));

/** el("td", {class: "num", dataset: {k: "v"}}, "text", childNode, ...) */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "dataset") Object.assign(node.dataset, v);
    else if (k === "text") node.textContent = v;
    else if (k.startsWith("on") && typeof v === "function") node.addEventListener(k.slice(2), v);
    else if (v === true) node.setAttribute(k, "");
    else node.setAttribute(k, String(v));
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

export function isNum(v) {
  return typeof v === "number" && Number.isFinite(v);
}

/** A number with `sig` significant digits, trailing zeros dropped (1.2e6, 0.0012, 345). */
export function fmtNum(v, sig = 4) {
  if (v === null || v === undefined) return "–";
  if (typeof v !== "number") return String(v);
  if (Number.isNaN(v)) return "NaN";
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "−∞";
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e6 || a < 1e-4) {
    const [m, e] = v.toExponential(sig - 1).split("e");
    return `${m.includes(".") ? m.replace(/\.?0+$/, "") : m}e${Number(e)}`;
  }
  return String(Number(v.toPrecision(sig)));
}

/** Fixed decimals, "–" for missing. */
export function fmtFixed(v, digits = 3) {
  return isNum(v) ? v.toFixed(digits) : "–";
}

export function fmtMs(seconds, digits = 1) {
  return isNum(seconds) ? `${(seconds * 1e3).toFixed(digits)} ms` : "–";
}

export function fmtBytes(n) {
  if (!isNum(n)) return "–";
  const u = ["B", "kB", "MB", "GB", "TB"];
  let i = 0;
  let x = n;
  while (x >= 1000 && i < u.length - 1) { x /= 1000; i++; }
  return `${i === 0 ? x : x.toFixed(x < 10 ? 2 : 1)} ${u[i]}`;
}

export function fmtDuration(s) {
  if (!isNum(s)) return "–";
  if (s < 60) return `${s.toFixed(s < 10 ? 2 : 1)} s`;
  const h = Math.floor(s / 3600);
  const m = Math.floor((s % 3600) / 60);
  const sec = Math.floor(s % 60);
  return h ? `${h} h ${m} min` : `${m} min ${sec} s`;
}

/** "2024-05-01T12:34:56.789Z" -> "2024-05-01 12:34:56" (the server gives UTC). */
export function fmtUtc(s) {
  if (!s) return "–";
  return String(s).replace("T", " ").replace(/\.\d+/, "").replace(/(Z|\+00:00)$/, "");
}

/** A parameter value (number, vector, matrix, string, bool) as compact text. */
export function fmtValue(v) {
  if (Array.isArray(v)) {
    if (v.length && Array.isArray(v[0])) return "[" + v.map(fmtValue).join(", ") + "]";
    return "[" + v.map((x) => fmtValue(x)).join(", ") + "]";
  }
  if (typeof v === "number") return fmtNum(v, 6);
  if (typeof v === "string") return JSON.stringify(v);
  return String(v);
}

/** The text of an API error for a person: the problem's detail (RFC 9457). */
export function errorText(err) {
  if (!err) return "unknown error";
  if (err.detailText) return err.detailText;
  return err.message || String(err);
}

export function showError(node, err, prefix = "") {
  if (!node) return;
  node.textContent = prefix + errorText(err);
  node.hidden = false;
}

export function showOk(node, text) {
  if (!node) return;
  node.textContent = text;
  node.hidden = false;
}

export function clearMsg(...nodes) {
  for (const n of nodes) if (n) { n.hidden = true; n.textContent = ""; }
}

/** A message at the bottom right; errors stay until dismissed, others fade after 6 s. */
export function toast(text, kind = "info") {
  const box = document.getElementById("messages");
  if (!box) return;
  const close = el("button", { type: "button", title: "dismiss", "aria-label": "dismiss" }, "×");
  const t = el("div", { class: "toast", dataset: { kind } }, el("span", {}, text), close);
  close.addEventListener("click", () => t.remove());
  box.append(t);
  while (box.children.length > 5) box.firstElementChild.remove();
  if (kind !== "error") setTimeout(() => t.remove(), 6000);
}

/** Call fn every ms, skipping beats while a call is still running or the page is hidden. */
export function every(ms, fn, { whenHidden = false } = {}) {
  let busy = false;
  const tick = async () => {
    if (busy || (!whenHidden && document.hidden)) return;
    busy = true;
    try { await fn(); } catch (e) { /* each caller shows its own errors */ } finally { busy = false; }
  };
  const id = setInterval(tick, ms);
  return { stop: () => clearInterval(id), now: tick };
}

/** The value of a CSS custom property of :root. */
export function cssVar(name, fallback = "#888") {
  const v = getComputedStyle(document.documentElement).getPropertyValue(name).trim();
  return v || fallback;
}

/** Parse "5, 5.5 6;7" into numbers; throws on anything that is not a positive number. */
export function parseNumberList(text) {
  const parts = String(text).split(/[\s,;]+/).filter(Boolean);
  if (!parts.length) throw new Error("give at least one frequency");
  return parts.map((p) => {
    const v = Number(p);
    if (!Number.isFinite(v) || v <= 0) throw new Error(`not a positive number: ${p}`);
    return v;
  });
}

/** Width of a y axis from its tick labels, so that no label is cut. */
export function axisSize(u, values) {
  if (!values || !values.length) return 50;
  return Math.max(40, Math.max(...values.map((v) => String(v ?? "").length)) * 7 + 20);
}
