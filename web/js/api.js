// REST access: JSON in and out, the bearer token on every mutating request, errors as
// ApiError with the problem's detail (RFC 9457 application/problem+json, the server's one
// error shape). A 401 raises the token banner.

const TOKEN_KEY = "twin-token";
let memoryToken = null; // when localStorage is unavailable

/** Events of the whole page: "car", "cars", "recordings", "params-changed", "unauthorized". */
export const bus = new EventTarget();

export function emit(name, detail) {
  bus.dispatchEvent(new CustomEvent(name, { detail }));
}

export function on(name, fn) {
  bus.addEventListener(name, (ev) => fn(ev.detail));
}

export function getToken() {
  try {
    return localStorage.getItem(TOKEN_KEY) || memoryToken;
  } catch (e) {
    return memoryToken;
  }
}

export function setToken(token) {
  memoryToken = token || null;
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch (e) { /* private mode: keep it in memory */ }
  emit("token", getToken());
}

/** Take ?token= from the address into localStorage and drop it from the address bar. */
export function initTokenFromUrl() {
  const url = new URL(window.location.href);
  const t = url.searchParams.get("token");
  if (t) {
    setToken(t);
    url.searchParams.delete("token");
    const rest = url.searchParams.toString();
    history.replaceState(null, "", url.pathname + (rest ? "?" + rest : "") + url.hash);
  }
}

export class ApiError extends Error {
  constructor(status, detail, method, path) {
    const text = detailToText(detail);
    super(status ? `${method} ${path}: ${status} ${text}` : `${method} ${path}: ${text}`);
    this.status = status;
    this.detail = detail;
    this.detailText = status ? `${statusWord(status)}: ${text}` : text;
  }
}

function statusWord(status) {
  return {
    400: "bad request", 401: "not authorised (token missing or wrong)", 404: "not found",
    409: "conflict", 413: "too large", 422: "refused", 500: "server error",
    502: "bad gateway", 503: "unavailable",
  }[status] || `HTTP ${status}`;
}

/** A problem's detail: a string (an older server: a list of {loc, msg} for validation). */
export function detailToText(detail) {
  if (detail === undefined || detail === null) return "";
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    return detail.map((d) => {
      if (d && typeof d === "object") {
        const loc = Array.isArray(d.loc) ? d.loc.filter((x) => x !== "body").join(".") : "";
        return (loc ? loc + ": " : "") + (d.msg || JSON.stringify(d));
      }
      return String(d);
    }).join("; ");
  }
  if (typeof detail === "object") return detail.message || JSON.stringify(detail);
  return String(detail);
}

/** What an error answer says: the problem's detail, else its title, else the body. */
export function problemDetail(data) {
  if (data && typeof data === "object") {
    if (data.detail !== undefined && data.detail !== null && data.detail !== "") return data.detail;
    if (data.title) return data.title;
  }
  return data;
}

function authHeaders(method) {
  const h = {};
  if (method !== "GET" && method !== "HEAD") {
    const t = getToken();
    if (t) h["Authorization"] = `Bearer ${t}`;
  }
  return h;
}

async function readBody(resp) {
  if (resp.status === 204) return null;
  const type = resp.headers.get("content-type") || "";
  const text = await resp.text();
  if (!text) return null;
  if (type.includes("json")) {
    try { return JSON.parse(text); } catch (e) { return text; }
  }
  return text;
}

/**
 * api("GET", "/api/cars"), api("PUT", "/api/params", {json: {...}}),
 * api("POST", "/api/comfort", {form: formData}).
 */
function noToken(method, path) {
  const err = new ApiError(401, "this browser has no token; changes need one", method, path);
  emit("unauthorized", err);
  return err;
}

export async function api(method, path, { json, form, signal } = {}) {
  // without a token a change is refused anyway: say so without asking the server
  if (method !== "GET" && method !== "HEAD" && !getToken()) throw noToken(method, path);
  const headers = authHeaders(method);
  let body;
  if (json !== undefined) {
    headers["Content-Type"] = "application/json";
    body = JSON.stringify(json);
  } else if (form !== undefined) {
    body = form;
  }
  let resp;
  try {
    resp = await fetch(path, { method, headers, body, signal, cache: "no-store" });
  } catch (e) {
    if (e && e.name === "AbortError") throw e;
    throw new ApiError(0, "server unreachable", method, path);
  }
  const data = await readBody(resp);
  if (!resp.ok) {
    const err = new ApiError(resp.status, problemDetail(data) || resp.statusText, method,
                             path);
    if (resp.status === 401) emit("unauthorized", err);
    throw err;
  }
  return data;
}

export const get = (path, opts) => api("GET", path, opts);

/** Multipart upload with progress (fetch has no upload progress). */
export function upload(path, file, { field = "file", onProgress } = {}) {
  if (!getToken()) return Promise.reject(noToken("POST", path));
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open("POST", path);
    const t = getToken();
    if (t) xhr.setRequestHeader("Authorization", `Bearer ${t}`);
    xhr.responseType = "text";
    if (onProgress) xhr.upload.addEventListener("progress", (ev) => {
      if (ev.lengthComputable) onProgress(ev.loaded / ev.total);
    });
    xhr.addEventListener("load", () => {
      let data = xhr.responseText;
      try { data = JSON.parse(xhr.responseText); } catch (e) { /* not JSON */ }
      if (xhr.status >= 200 && xhr.status < 300) return resolve(data);
      const err = new ApiError(xhr.status, problemDetail(data) || xhr.statusText, "POST",
                               path);
      if (xhr.status === 401) emit("unauthorized", err);
      reject(err);
    });
    xhr.addEventListener("error", () => reject(new ApiError(0, "server unreachable", "POST", path)));
    const fd = new FormData();
    fd.append(field, file, file.name);
    xhr.send(fd);
  });
}
