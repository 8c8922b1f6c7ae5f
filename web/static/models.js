// Models: the team's trained or uploaded networks, what each learned from and how its training ended,
// with its training curves and checkpoint, the way to track clips with it (a job, or a live stream) and to its
// runs, renaming and deletion.
import { deleteButton, download, el, fmt, renameButton, shell, showError, teamModels, when } from "/web/app.js";
import { curvesPanel } from "/web/curves.js";

// The last loss of each stage the network learned: the detector's total, the 3D centres' L3D, the matching's F1.
const LOSSES = [["det", "total", "det loss"], ["3drl", "3d", "L3D"], ["assoc", "match_f1", "match F1"]];
const COLUMNS = 8 + LOSSES.length;  // the table's: a curves row spans them all

function modelTable(models, onChanged) {
  if (!models.length) return el("div", { class: "empty" }, "No models yet: submit a train job or upload a checkpoint.");
  return el("table", { class: "data", "data-testid": "model-table" },
    el("thead", {}, el("tr", {}, ["ID", "Name", "Network", "Clips"].map((h) => el("th", {}, h)),
      ["Steps", ...LOSSES.map(([, , h]) => h)].map((h) => el("th", { class: "num" }, h)),
      ["Job", "Created", ""].map((h) => el("th", {}, h)))),
    el("tbody", {}, models.flatMap((m) => {
      const losses = m.metrics?.losses ?? {};
      const curves = curvesPanel(`/v1/models/${m.id}/curves`);
      const below = el("tr", { "data-curves": m.id, style: "display:none" }, el("td", { colspan: COLUMNS }, curves));
      const toggle = el("button", { class: "secondary", onclick: () => {
        const opening = below.style.display === "none";
        below.style.display = opening ? "" : "none";
        if (opening) curves.refresh().catch((e) => showError(curves, e));
      } }, "Curves");
      return [el("tr", { "data-model": m.id },
        el("td", { class: "mono" }, m.id), el("td", {}, m.name), el("td", {}, m.config?.train?.net ?? "—"),
        el("td", {}, (m.config?.clip_ids ?? []).flatMap((c, i) => [i ? ", " : "", el("a", { href: `/web/clip.html?id=${c}` }, c)])),
        el("td", { class: "num" }, m.metrics?.steps ?? "—"),
        LOSSES.map(([stage, key]) => el("td", { class: "num" }, fmt(losses[stage]?.[key]))),
        el("td", {}, m.job_id != null ? el("a", { href: `/web/job.html?id=${m.job_id}` }, m.job_id) : "uploaded"),
        el("td", { class: "muted" }, when(m.created_at)),
        el("td", {}, el("div", { class: "actions" },
          el("a", { class: "button secondary writes", href: `/web/jobs.html?kind=track&model_version_id=${m.id}` }, "Track…"),
          el("a", { class: "button secondary", href: `/web/runs.html?model=${m.id}` }, "Runs"),
          el("a", { class: "button secondary", href: `/web/stream.html?model=${m.id}` }, "Stream"),
          toggle,
          el("button", { class: "secondary", "data-testid": "checkpoint",
            onclick: () => download(`/v1/models/${m.id}/checkpoint`, `model-${m.id}.pt`) }, "Checkpoint"),
          renameButton(`model ${m.id}`, `/v1/models/${m.id}`, m.name, onChanged),
          deleteButton(`Model ${m.id}`, `/v1/models/${m.id}`,
            `Delete model ${m.id} (${m.name}) and its checkpoint? Its runs stay, without a model.`, onChanged)))), below];
    })));
}

shell("models", async (main) => {
  const show = async () => {
    const models = await teamModels();
    main.replaceChildren(el("h1", {}, "Models"), el("div", { class: "panel" }, modelTable(models, show)));
  };
  await show();
});
