// Runs: the team's tracking runs with their headline metrics, narrowed to a clip or a model
// (`runs.html?model=N&clip=C`) and a page at a time (`&offset=`), the listed runs scored together, every
// run of the filters' tracks in one zip, and deletion.
import { deleteButton, download, el, listPage, newestAnd, pageOffset, pager, param, runOrigin, setQuery, shell, showError,
  teamModels, when, LIST_LIMIT } from "/web/app.js";
import { headline } from "/web/metrics.js";

function runTable(runs, onDeleted, narrowed) {
  if (!runs.length) {
    return el("div", { class: "empty" }, narrowed ? "No runs of this clip and model." : "No runs yet: submit a track job or stream a video.");
  }
  return el("table", { class: "data", "data-testid": "run-table" },
    el("thead", {}, el("tr", {}, ["ID", "Clip", "Source", "Model", "HOTA %", "MOTA %", "IDF1 %", "Created", ""]
      .map((h, i) => el("th", { class: i >= 4 && i <= 6 ? "num" : null }, h)))),
    el("tbody", {}, runs.map((r) => el("tr", { class: "link", "data-run": r.id,
      onclick: () => { location.href = `/web/run.html?id=${r.id}`; } },
    el("td", { class: "mono" }, r.id),
    el("td", {}, r.clip_id != null ? el("a", { href: `/web/clip.html?id=${r.clip_id}&run=${r.id}`,
      onclick: (e) => e.stopPropagation() }, r.clip_id) : "—"),
    el("td", {}, r.source, runOrigin(r) ? el("div", { class: "muted", "data-testid": "run-origin" }, runOrigin(r)) : null),
    el("td", {}, r.model_version_id ?? "—"),
    headline(r).map((v) => el("td", { class: "num" }, v)), el("td", { class: "muted" }, when(r.created_at)),
    el("td", {}, deleteButton(`Run ${r.id}`, `/v1/runs/${r.id}`, `Delete run ${r.id} and its tracks?`, onDeleted))))));
}

const FORMATS = ["mot", "kitti", "json"];

function filter(label, name, choices) {
  const wanted = param(name) ?? "";
  return el("select", { "aria-label": label, "data-filter": name }, el("option", { value: "" }, `all ${label.toLowerCase()}s`),
    choices.map(([value, text]) => el("option", { value: String(value), selected: String(value) === wanted || null }, text)));
}

shell("runs", async (main) => {
  const [clips, models] = await Promise.all([newestAnd("/v1/clips", "clip_id", [param("clip")].filter(Boolean)), teamModels()]);
  const filters = [filter("Clip", "clip", clips.map((c) => [c.id, `${c.id} · ${c.name}`])),
    filter("Model", "model", models.map((m) => [m.id, `${m.id} · ${m.name}`]))];
  const list = el("div", {}, el("div", { class: "empty" }, "Loading…"));
  const message = el("div");
  let shown = [];
  let query = new URLSearchParams();
  const exports = FORMATS.map((f) => el("button", { class: "secondary", disabled: true, onclick: () =>
    download(`/v1/runs/export?format=${f}&${query}`, `runs-${f}.zip`)
      .catch((e) => showError(message, e)) }, `Tracks (${f.toUpperCase()} zip)`));
  const evaluate = el("a", { class: "button secondary writes" }, "Evaluate together…");
  let offset = pageOffset();
  const show = async () => {
    query = new URLSearchParams();
    const [clip, model] = filters.map((f) => f.value);
    if (clip) query.set("clip_id", clip);
    if (model) query.set("model_version_id", model);
    setQuery({ clip, model, offset });
    const page = await listPage(`/v1/runs?limit=${LIST_LIMIT}&offset=${offset}&${query}`);
    shown = page.items;
    exports.forEach((b) => { b.disabled = !shown.length; });
    evaluate.href = `/web/jobs.html?kind=evaluate&run_ids=${shown.map((r) => r.id).join(",")}`;
    evaluate.style.display = shown.length ? "" : "none";
    const go = (to) => { offset = to; show().catch((e) => showError(list, e)); };
    list.replaceChildren(pager(page, "runs", LIST_LIMIT, offset, go, "; the zips hold every page's"),
      runTable(shown, show, Boolean(clip || model)));
  };
  filters.forEach((f) => f.addEventListener("change", () => { offset = 0; show().catch((e) => showError(list, e)); }));
  main.replaceChildren(el("h1", {}, "Runs"), el("div", { class: "panel" },
    el("div", { class: "controls", style: "padding-top:0" }, ...filters, el("span", { style: "flex:1" }),
      el("span", { class: "muted" }, "These runs:"), evaluate, ...exports), message, list));
  await show();
});
