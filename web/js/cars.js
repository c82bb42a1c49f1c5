// The car list with the live twin's health, refreshed every 2 s, and the selected car
// that the other panels follow (kept in localStorage "twin-car").

import { api, get, emit } from "./api.js";
import { $, $$, el, fmtMs, fmtNum, isNum, showError, clearMsg, every, errorText, toast } from "./util.js";

const CAR_KEY = "twin-car";
let cars = [];
let selected = null;

try { selected = localStorage.getItem(CAR_KEY); } catch (e) { /* none kept */ }

export function selectedCar() {
  return selected;
}

export function currentCars() {
  return cars;
}

export function selectCar(car) {
  if (!car || car === selected) return;
  selected = car;
  try { localStorage.setItem(CAR_KEY, car); } catch (e) { /* not kept */ }
  renderList();
  syncSelects();
  emit("car", car);
}

/** Sum of the numbers in a value that may be a number or a (nested) object of numbers. */
function total(v) {
  if (isNum(v)) return v;
  if (v && typeof v === "object") return Object.values(v).reduce((a, x) => a + total(x), 0);
  return 0;
}

/** "ok" | "warn" | "bad" and the reasons, from the entry of GET /api/cars. */
export function classify(entry) {
  const h = entry.health || {};
  const stale = isNum(entry.stale_s) ? entry.stale_s : h.stale_s;
  const reasons = [];
  let state = "ok";
  if (entry.status === "failed") {
    // the twin of this car stopped: the server says why; a restart or a new set starts it
    return { state: "bad", reasons: [`twin failed: ${entry.reason || "no reason given"}`], stale };
  }
  if (!isNum(stale) || stale > 5) { state = "bad"; reasons.push(isNum(stale) ? `no data for ${stale.toFixed(0)} s` : "no data yet"); }
  else if (stale > 1) { state = "warn"; reasons.push(`no data for ${stale.toFixed(1)} s`); }
  if (isNum(h.lag_s) && h.lag_s > 0.25) {
    if (state === "ok") state = "warn";
    reasons.push(`twin ${(h.lag_s * 1e3).toFixed(0)} ms behind`);
  }
  return { state, reasons, stale };
}

function carItem(entry) {
  const h = entry.health || {};
  const { state, reasons, stale } = classify(entry);
  const drops = total(h.drops);
  const missing = total(h.missing_batches);
  const bridged = total(h.bridged_samples);
  const stats = [
    ["latency", isNum(h.latency_median_s) ? `${(h.latency_median_s * 1e3).toFixed(2)} / p99 ${(h.latency_p99_s * 1e3).toFixed(1)} ms` : "–"],
    ["lag", fmtMs(h.lag_s, 1)],
    ["stale", isNum(stale) ? `${stale.toFixed(stale < 10 ? 2 : 0)} s` : "–"],
    ["drops", `${fmtNum(drops)}${missing ? ` · ${fmtNum(missing)} missing` : ""}`],
    ["late / bridged", `${fmtNum(total(h.late_batches))} / ${fmtNum(bridged)}`],
    ["samples", isNum(h.samples) ? h.samples.toLocaleString("en") : "–"],
    ["resets", fmtNum(total(h.resets))],
    ["parameters", isNum(entry.params_version) ? `v${entry.params_version}` : (h.params && h.params.digest ? `own file ${h.params.digest.slice(0, 8)}` : "–")],
  ];
  const li = el("li", {
    dataset: { car: entry.car, health: state },
    "aria-selected": entry.car === selected ? "true" : "false",
    title: reasons.length ? reasons.join("; ") : "receiving data, twin keeping up",
    tabindex: "0",
  },
  el("div", { class: "car-name" }, el("span", { class: "dot", dataset: { health: state } }), entry.car),
  el("dl", { class: "car-stats" }, stats.flatMap(([k, v]) => [el("dt", {}, k), el("dd", {}, v)])),
  entry.followed_here === false ? el("div", { class: "small muted car-elsewhere" },
    `followed by worker ${entry.worker}: plots from its outputs on the bus; restart, 3D view and live gap diagnosis for this server's own cars only`) : null,
  entry.status === "failed" && entry.followed_here !== false ? failedLine(entry) :
    reasons.length ? el("div", { class: "small muted" }, reasons.join("; ")) : null);
  li.addEventListener("click", () => selectCar(entry.car));
  li.addEventListener("keydown", (ev) => { if (ev.key === "Enter" || ev.key === " ") selectCar(entry.car); });
  return li;
}

/** A failed car: its reason and a button that starts its twin again (token needed). */
function failedLine(entry) {
  const button = el("button", { type: "button", class: "car-restart", title: `POST /api/cars/${entry.car}/restart` }, "restart twin");
  button.addEventListener("click", async (ev) => {
    ev.stopPropagation();
    button.disabled = true;
    try {
      const r = await api("POST", `/api/cars/${entry.car}/restart`);
      toast(r.status === "running" ? `${entry.car}: twin running again` : `${entry.car}: still failed: ${r.reason}`, r.status === "running" ? "ok" : "error");
      refresh();
    } catch (e) {
      toast(`${entry.car}: restart refused: ${errorText(e)}`, "error");
      button.disabled = false;
    }
  });
  return el("div", { class: "car-failed" }, el("span", {}, `twin failed: ${entry.reason || "?"}`), button);
}

function renderList() {
  const ul = $("#car-list");
  ul.replaceChildren(...cars.map(carItem));
  $("#cars-empty").hidden = cars.length > 0;
}

/** Fill every <select class="car-select"> with the cars, the selected one chosen. */
function syncSelects() {
  for (const sel of $$("select.car-select")) {
    const names = cars.map((c) => c.car);
    if (selected && !names.includes(selected)) names.unshift(selected);
    const have = Array.from(sel.options).map((o) => o.value);
    if (have.join("\n") !== names.join("\n")) {
      sel.replaceChildren(...names.map((n) => el("option", { value: n }, n)));
    }
    if (selected) sel.value = selected;
  }
}

async function refresh() {
  try {
    const list = await get("/api/cars");
    cars = Array.isArray(list) ? list : [];
    clearMsg($("#cars-error"));
    $("#cars-updated").textContent = new Date().toLocaleTimeString("en-GB");
    // a remembered car is kept only while the server knows it
    if (cars.length && !cars.some((c) => c.car === selected)) selectCar(cars[0].car);
    renderList();
    syncSelects();
    emit("cars", cars);
  } catch (e) {
    showError($("#cars-error"), e, "car list: ");
  }
}

export function initCars() {
  for (const sel of $$("select.car-select")) {
    if (sel.id === "scene-car") continue; // the 3D view changes car on "Apply"
    sel.addEventListener("change", () => selectCar(sel.value));
  }
  refresh();
  every(2000, refresh);
}
