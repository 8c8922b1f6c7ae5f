// Runs: every tracking run of the team with its headline metrics, and deletion.
import { api, deleteButton, el, rows, shell, when } from "/web/app.js";
import { collectTables } from "/web/metrics.js";

const headline = (run) => {
  const table = collectTables(run.metrics ?? {})[0];
  const combined = table && (table.rows.COMBINED ?? Object.values(table.rows)[0]);
  return ["HOTA", "MOTA", "IDF1"].map((c) => (combined?.[c] == null ? "—" : (100 * combined[c]).toFixed(1)));
};

function runTable(runs, onDeleted) {
  if (!runs.length) return el("div", { class: "empty" }, "No runs yet: submit a track job or stream a video.");
  return el("table", { class: "data", "data-testid": "run-table" },
    el("thead", {}, el("tr", {}, ["ID", "Clip", "Source", "Model", "HOTA %", "MOTA %", "IDF1 %", "Created", ""]
      .map((h, i) => el("th", { class: i >= 4 && i <= 6 ? "num" : null }, h)))),
    el("tbody", {}, runs.map((r) => el("tr", { class: "link", "data-run": r.id,
      onclick: () => { location.href = `/web/run.html?id=${r.id}`; } },
    el("td", { class: "mono" }, r.id),
    el("td", {}, r.clip_id != null ? el("a", { href: `/web/clip.html?id=${r.clip_id}&run=${r.id}`,
      onclick: (e) => e.stopPropagation() }, r.clip_id) : "—"),
    el("td", {}, r.source), el("td", {}, r.model_version_id ?? "—"),
    headline(r).map((v) => el("td", { class: "num" }, v)), el("td", { class: "muted" }, when(r.created_at)),
    el("td", {}, deleteButton(`Run ${r.id}`, `/v1/runs/${r.id}`, `Delete run ${r.id} and its tracks?`, onDeleted))))));
}

shell("runs", async (main) => {
  const show = async () => main.replaceChildren(el("h1", {}, "Runs"),
    el("div", { class: "panel" }, runTable(rows(await api("/v1/runs")), show)));
  await show();
});
