// One run: metrics tables and plots, exports (tracks and the 3D scene), the way to the viewers, evaluation and deletion.
import { api, deleteButton, download, el, param, runOrigin, shell, showError, when } from "/web/app.js";
import { metricsPanels } from "/web/metrics.js";

// The run's tracks as files; CVAT's MOT 1.1 zip opens in CVAT to correct them, and its export uploads back as
// the clip's labels (the clip page's Labels).
const TRACK_FORMATS = [["kitti", "txt"], ["mot", "txt"], ["json", "json"], ["cvat", "zip"]];

shell("runs", async (main) => {
  const id = Number(param("id"));
  const run = await api(`/v1/runs/${id}`);
  document.title = `Run ${id} · P3DTrack`;
  const message = el("div");
  const save = (path, name) => download(path, name).catch((e) => showError(message, e));
  const exports = el("div", { class: "controls", "data-testid": "exports" },
    TRACK_FORMATS.map(([f, ext]) => el("button", { class: "secondary", onclick: () => save(`/v1/runs/${id}/export?format=${f}`,
      `run${id}-${f}.${ext}`) }, `Tracks (${f.toUpperCase()})`)),
    el("button", { class: "secondary", onclick: () => save(`/v1/viewer/runs/${id}/scene.viser`, `run${id}.viser`) },
      "3D recording (.viser)"),
    el("button", { class: "secondary", onclick: () => save(`/v1/viewer/runs/${id}/scene.html`, `run${id}-3d.html`) },
      "3D scene (HTML)"));
  const open3d = el("button", { onclick: async () => {
    try { window.open((await api(`/v1/viewer/runs/${id}/live`, { method: "POST" })).url, "_blank"); }
    catch (error) { showError(message, error); }
  } }, "Open 3D viewer");
  const remove = deleteButton(`Run ${id}`, `/v1/runs/${id}`, `Delete run ${id} and its tracks?`,
    () => { location.href = "/web/runs.html"; });
  main.replaceChildren(
    el("h1", {}, `Run ${id}`),
    el("div", { class: "row" },
      el("div", { class: "panel grow" }, el("h2", {}, "Run"),
        el("dl", { class: "facts" },
          el("dt", {}, "Clip"), el("dd", {}, run.clip_id != null ? el("a", { href: `/web/clip.html?id=${run.clip_id}&run=${id}` },
            `clip ${run.clip_id} (play with tracks)`) : "—"),
          el("dt", {}, "Source"), el("dd", {}, run.source,
            runOrigin(run) ? el("span", { class: "muted", "data-testid": "run-origin" }, ` (${runOrigin(run)})`) : ""),
          ...(run.config?.copied_from != null ? [el("dt", {}, "Copy of"),
            el("dd", {}, el("a", { href: `/web/run.html?id=${run.config.copied_from}` }, `run ${run.config.copied_from}`))] : []),
          el("dt", {}, "Model"), el("dd", {}, run.model_version_id ?? "—"),
          el("dt", {}, "Job"), el("dd", {}, run.job_id != null ? el("a", { href: `/web/job.html?id=${run.job_id}` }, run.job_id) : "—"),
          el("dt", {}, "Created"), el("dd", {}, when(run.created_at)),
          ...(run.metrics?.errors && run.clip_id != null ? [el("dt", {}, "Errors"), el("dd", { "data-testid": "run-error-counts" },
            el("a", { href: `/web/clip.html?id=${run.clip_id}&run=${id}` }, `${run.metrics.errors.FN} FN · ${run.metrics.errors.FP} FP · `
              + `${run.metrics.errors.IDSW} IDSW (see them)`))] : [])),
        el("div", { class: "controls" },
          el("a", { class: "button secondary writes", href: `/web/jobs.html?kind=evaluate&run_id=${id}` }, "Evaluate…"),
          el("a", { class: "button secondary writes", href: `/web/jobs.html?kind=render&run_id=${id}` }, "Render video…"),
          el("button", { class: "secondary writes", title: "A new run with these boxes, to correct while this one stays as it is",
            onclick: async () => {
              try { location.href = `/web/run.html?id=${(await api(`/v1/runs/${id}/copy`, { method: "POST" })).id}`; }
              catch (error) { showError(message, error); }
            } }, "Copy"), remove)),
      el("div", { class: "panel grow" }, el("h2", {}, "View and export"), el("div", { class: "controls" }, open3d), exports,
        el("details", {}, el("summary", { class: "muted" }, "Configuration"),
          el("pre", { class: "mono" }, JSON.stringify(run.config ?? {}, null, 2))))),
    message,
    ...metricsPanels(run.metrics));
});
