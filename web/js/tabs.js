// Tabs from the address's #hash (#live, #comfort, ...), so a reload keeps the view.

import { emit } from "./api.js";
import { $$ } from "./util.js";

const TABS = ["live", "comfort", "ident", "gap", "params", "recordings", "scene"];
let current = null;

export function currentTab() {
  return current;
}

export function showTab(name) {
  if (!TABS.includes(name)) name = "live";
  if (location.hash !== `#${name}`) history.replaceState(null, "", `${location.pathname}${location.search}#${name}`);
  if (name === current) return;
  current = name;
  for (const sec of $$("section.tab")) sec.hidden = sec.dataset.tab !== name;
  for (const a of $$("#tabs a")) a.setAttribute("aria-selected", String(a.dataset.tab === name));
  document.body.dataset.tab = name;
  emit("tab", name);
}

export function initTabs() {
  for (const a of $$("#tabs a")) {
    a.addEventListener("click", (ev) => { ev.preventDefault(); showTab(a.dataset.tab); });
  }
  window.addEventListener("hashchange", () => showTab(location.hash.slice(1)));
}

export function showInitialTab() {
  showTab(location.hash.slice(1) || "live");
}
