// Shared by every page: the team's API key, JSON calls with it, the page shell and small DOM helpers.

const KEY = "p3dtrack.apiKey";

export const apiKey = () => localStorage.getItem(KEY) || "";
export const setApiKey = (key) => (key ? localStorage.setItem(KEY, key) : localStorage.removeItem(KEY));

export class ApiError extends Error {
  constructor(status, detail) {
    super(describe(detail) || `HTTP ${status}`);
    this.status = status;
    this.detail = detail;
  }
}

// FastAPI errors come as {detail: "..."}, {detail: {error, file, line, field}} or a validation list.
function describe(detail) {
  if (detail == null) return "";
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) return detail.map((d) => `${d.field ?? (d.loc || []).join(".")}: ${d.message ?? d.msg}`).join("\n");
  if (detail.detail !== undefined) return describe(detail.detail);
  const error = detail.error || detail.message || JSON.stringify(detail);
  // FormatError messages already name their file, line and field; other errors get them appended.
  const where = [[detail.file, detail.file], [detail.line, `line ${detail.line}`], [detail.field, `field ${detail.field}`]]
    .filter(([value]) => value != null && !error.includes(String(value))).map(([, text]) => text).join(", ");
  return where ? `${error} (${where})` : error;
}

export function authHeaders(extra = {}) {
  const key = apiKey();
  return key ? { ...extra, Authorization: `Bearer ${key}` } : extra;
}

// A call of the API with the team's key: `body` goes as JSON, or as a multipart form when it is FormData (a file).
export async function api(path, { method = "GET", body, raw = false } = {}) {
  const init = { method, headers: authHeaders() };
  if (body instanceof FormData) init.body = body;
  else if (body !== undefined) {
    init.body = JSON.stringify(body);
    init.headers["Content-Type"] = "application/json";
  }
  const res = await fetch(path, init);
  if (!res.ok) {
    let detail;
    try { detail = await res.json(); } catch { detail = await res.text().catch(() => ""); }
    throw new ApiError(res.status, detail);
  }
  if (raw) return res;
  return res.status === 204 ? null : res.json();
}

// The most rows a page asks a list endpoint for at once (the API's own cap); more come page by page.
export const LIST_LIMIT = 1000;

// The page's address with `changes` made to its query (an empty value removed), kept without a reload, so
// that a reload or a shared link shows the same filters and page.
export function setQuery(changes) {
  const query = new URLSearchParams(location.search);
  for (const [name, value] of Object.entries(changes)) {
    if (value === "" || value == null || value === 0) query.delete(name);
    else query.set(name, value);
  }
  const text = query.toString();
  history.replaceState(null, "", text ? `?${text}` : location.pathname);
}

// A page of a list endpoint's rows, and how many rows the whole list holds (its X-Total-Count header).
export async function listPage(path) {
  const res = await api(path, { raw: true });
  const items = rows(await res.json());
  return { items, total: res.headers.has("X-Total-Count") ? Number(res.headers.get("X-Total-Count")) : items.length };
}

// Where a list page is in its list (`?offset=`): which rows of how many it shows, and Newer / Older when
// there are more. `go(offset)` shows another page.
export const pageOffset = () => Math.max(0, Math.floor(Number(param("offset"))) || 0);
export function pager({ items, total }, what, limit, offset, go, note = "") {
  if (!offset && items.length >= total) return "";
  const move = (label, to, enabled) => el("button", { class: "secondary", disabled: !enabled || null, onclick: () => go(to) }, label);
  return el("div", { class: "controls", "data-testid": "pager" },
    el("span", { class: "muted" }, items.length ? `Showing ${what} ${offset + 1}–${offset + items.length} of ${total}, newest first${note}`
      : `No ${what} past the ${total} there are.`),
    move("‹ Newer", Math.max(0, offset - limit), offset > 0), move("Older ›", offset + limit, offset + items.length < total));
}

// List endpoints may answer a bare list or a page object; the pages only need the rows.
export const rows = (resp) => (Array.isArray(resp) ? resp : resp?.items ?? resp?.results ?? []);

// The team's newest rows of a list (`/v1/clips`, `/v1/runs`) and, beyond them, those `ids` name (`key`
// repeated): a link to an old clip or run, found by a search or on a later page, still finds it in a picker.
export async function newestAnd(path, key, ids) {
  const newest = rows(await api(`${path}?limit=${LIST_LIMIT}`));
  const have = new Set(newest.map((r) => r.id));
  const missing = [...new Set(ids.map(Number))].filter((i) => Number.isInteger(i) && !have.has(i)).slice(0, LIST_LIMIT);
  if (!missing.length) return newest;
  const named = rows(await api(`${path}?limit=${LIST_LIMIT}&${missing.map((i) => `${key}=${i}`).join("&")}`));
  return [...newest, ...named].sort((a, b) => b.id - a.id);
}

// Whether a run is the tracker's own output: "copy of run 5 · 2 edits", or "" for an untouched original.
export function runOrigin(run) {
  const edits = run.config?.edits?.length ?? 0;
  return [run.config?.copied_from != null ? `copy of run ${run.config.copied_from}` : "",
    edits ? `${edits} edit${edits === 1 ? "" : "s"}` : ""].filter(Boolean).join(" · ");
}

// The team's models, newest first (the models page and the stream page's choice).
export const teamModels = async () => rows(await api("/v1/models")).sort((a, b) => b.id - a.id);

export async function blobUrl(path) {
  const res = await api(path, { raw: true });
  return URL.createObjectURL(await res.blob());
}

export async function download(path, filename) {
  const url = await blobUrl(path);
  const a = el("a", { href: url, download: filename });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 60_000);
}

// Server-sent events over fetch: EventSource cannot send the Authorization header.
export async function streamEvents(path, onEvent, signal) {
  const res = await fetch(path, { headers: authHeaders({ Accept: "text/event-stream" }), signal });
  if (!res.ok || !res.body) throw new ApiError(res.status, await res.text().catch(() => ""));
  const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value;
    let cut;
    while ((cut = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, cut);
      buffer = buffer.slice(cut + 2);
      const data = block.split("\n").filter((l) => l.startsWith("data:")).map((l) => l.slice(5).trim()).join("\n");
      const type = (block.split("\n").find((l) => l.startsWith("event:")) || "event: message").slice(6).trim();
      if (data) onEvent(type, JSON.parse(data));
    }
  }
}

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v == null || v === false) continue;
    if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (k === "class") node.className = v;
    else if (k === "style") node.style.cssText = v;
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) if (c != null && c !== false) node.append(c instanceof Node ? c : String(c));
  return node;
}

export const badge = (state) => el("span", { class: `badge ${state}` }, state);
export const when = (iso) => (iso ? new Date(iso).toLocaleString() : "—");
export const fmt = (v, digits = 3) =>
  v == null || Number.isNaN(v) ? "—" : typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toFixed(digits)) : String(v);
export const param = (name) => new URLSearchParams(location.search).get(name);

// An SVG element, as `el` makes HTML ones (the charts).
export function svg(tag, attrs, ...children) {
  const node = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  node.append(...children);
  return node;
}

export function progressBar(fraction, state = "") {
  const pct = Math.round(Math.max(0, Math.min(1, fraction || 0)) * 100);
  return el("div", { class: `progress ${state}`, role: "progressbar", "aria-valuenow": pct, title: `${pct}%` },
    el("div", { style: `width:${pct}%` }));
}

export function showError(container, error) {
  container.replaceChildren(el("div", { class: "error", "data-testid": "error" }, error.message || String(error)));
}

// A Delete (or Revoke, ...) button for one row: asks `question` first, sends DELETE `path`, and on a
// refusal (a job still using what would go, a team's last key) says the server's reason.
export function deleteButton(what, path, question, onDeleted, verb = "Delete") {
  return el("button", { class: "danger writes", "data-testid": verb.toLowerCase(), onclick: async (event) => {
    event.stopPropagation();
    if (!confirm(question)) return;
    try { await api(path, { method: "DELETE" }); }
    catch (error) { alert(`${what} was not ${verb.toLowerCase()}d: ${error.message}`); return; }
    onDeleted();
  } }, verb);
}

// A Rename… button for a clip or a model: asks for the new name (the current one offered), sends PATCH
// `path`, and on a refusal says the server's reason.
export function renameButton(what, path, name, onRenamed) {
  let current = name;
  return el("button", { class: "secondary writes", "data-testid": "rename", onclick: async (event) => {
    event.stopPropagation();
    const wanted = prompt(`New name for ${what}:`, current);
    if (wanted === null || wanted.trim() === current) return;
    try {
      const renamed = await api(path, { method: "PATCH", body: { name: wanted } });
      current = renamed.name;
      onRenamed(renamed);
    } catch (error) { alert(`${what} was not renamed: ${error.message}`); }
  } }, "Rename…");
}

// Links to the new-job form for clips: pseudo-label and track each (one job per clip), train one network on
// them. `scope` words them: "one" clip, "all" the team's clips, or "these" (a page of them, or those found).
export function clipJobLinks(ids, scope) {
  const which = scope === "all" ? " all" : ` these ${ids.length}`;
  return el("div", { class: "controls writes", "data-testid": "clip-jobs" }, [["pseudolabel", "clip_id", "Pseudo-label", "Pseudo-label"],
    ["train", "clip_ids", "Train", "Train on"], ["track", "clip_id", "Track", "Track"]].map(([kind, key, one, many]) =>
    el("a", { class: "button secondary", href: `/web/jobs.html?kind=${kind}&${key}=${ids.join(",")}` },
      `${scope === "one" ? one : `${many}${which}`}…`)));
}

// Whether the page's key is read-only (known once `shell` has asked, before a page's `load` runs).
export const readOnly = () => document.body.classList.contains("read-only");

// The page shell: navigation and the API key field. `load(main, team)` runs once a key is known (`team`: GET
// /v1/team's answer) and again when it changes.
// With a read-only key the body is marked `read-only`, and what only a full key may do (elements of class
// `writes`: uploads, job forms and links to them, rename, delete, cancel) is hidden rather than refused.
export function shell(active, load) {
  const input = el("input", { type: "password", autocomplete: "off", placeholder: "API key (p3d_...)", value: apiKey(), "aria-label": "API key",
    id: "api-key" });
  const save = el("button", { class: "secondary", onclick: () => { setApiKey(input.value.trim()); location.reload(); } },
    "Use key");
  const nav = [["clips", "Clips"], ["jobs", "Jobs"], ["runs", "Runs"], ["models", "Models"], ["stream", "Live stream"], ["team", "Team"]].map(([page, label]) =>
    el("a", { href: `/web/${page}.html`, class: page === active ? "active" : null }, label));
  document.body.prepend(el("header", { class: "top" },
    el("div", { class: "brand" }, "P3D", el("span", {}, "Track")), el("nav", {}, nav),
    el("div", { class: "key" }, "Team key", input, save)));
  const main = document.querySelector("main");
  if (!apiKey()) {
    main.replaceChildren(el("div", { class: "panel notice", "data-testid": "need-key" },
      "Enter your team's API key above (create one with ", el("code", {}, "p3dtrack team create NAME"), ")."));
    return;
  }
  api("/v1/team").then((team) => {
    if (team.read_only) {
      document.body.classList.add("read-only");
      document.querySelector("header.top .key").prepend(el("span", { class: "badge readonly", "data-testid": "read-only",
        title: "This key browses the team's clips, jobs, runs and models; changing them takes a full key" }, "read-only key"));
    }
    return load(main, team);
  }).catch((error) => {
    const box = el("div");
    main.prepend(box);
    showError(box, error);
  });
}
