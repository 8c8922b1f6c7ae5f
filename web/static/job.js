// One job: live progress over server-sent events, the stages it went through, its error, result (runs scored
// together as a table), a train job's training curves (refreshed as it trains), the files it made (a render
// job's video) and cancel.
import { api, badge, blobUrl, download, el, param, progressBar, shell, showError, streamEvents, when } from "/web/app.js";
import { curvesPanel } from "/web/curves.js";
import { FINAL, cancelButton } from "/web/job-actions.js";
import { metricsPanels } from "/web/metrics.js";

// Runs scored together (an evaluate job's run_ids): a table of each run's headline figures and the combined
// ones, with its chart, as the run page shows one run's.
function scoredTogether(result) {
  if (!result?.runs) return [];
  const { run_ids: _ids, combined: _combined, runs, ...combinedRow } = result;
  return metricsPanels({ "Runs scored together": {
    ...Object.fromEntries(Object.entries(runs).map(([id, figures]) => [`run ${id}`, figures])), COMBINED: combinedRow } });
}

function resultLinks(result) {
  const links = [];
  if (result?.run_id != null) links.push(el("a", { class: "button secondary", href: `/web/run.html?id=${result.run_id}` },
    `Run ${result.run_id}`));
  if (result?.model_version_id != null) links.push(el("span", { class: "badge" }, `model ${result.model_version_id}`));
  return links;
}

// The files a job made (its result's `files`: a render job's video, a probe's thumbnails), each shown (a
// video plays, an image is drawn) and downloadable. Fetched once, with the team's key, when the job is done.
function jobFiles(job) {
  const names = job.result?.files ?? [];
  if (!names.length) return null;
  const box = el("div", { class: "panel", "data-testid": "job-files" }, el("h2", {}, "Files"));
  for (const name of names) {
    const path = `/v1/jobs/${job.id}/files/${encodeURIComponent(name)}`;
    const view = el("div");
    box.append(el("div", { class: "controls" }, el("span", { class: "mono" }, name),
      el("button", { class: "secondary", onclick: () => download(path, `job${job.id}-${name}`).catch((e) => showError(view, e)) },
        "Download")), view);
    if (/\.(webm|jpg|png)$/.test(name)) {
      blobUrl(path).then((url) => view.replaceChildren(name.endsWith(".webm")
        ? el("video", { src: url, controls: true, "data-testid": "job-video", style: "max-width:100%" })
        : el("img", { src: url, alt: name, style: "max-width:100%" }))).catch((e) => showError(view, e));
    }
  }
  return box;
}

function duration(seconds) {
  const s = Math.max(0, Math.round(seconds));
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${s % 60} s`;
  return `${Math.floor(s / 3600)} h ${Math.floor((s % 3600) / 60)} min`;
}

// The job's stage log (the server keeps it): when each stage began and how long it took, the last one
// until the job ended (or until now while it runs).
function stageList(job) {
  if (!job.stages.length) {
    return el("div", { class: "empty" }, job.state === "queued" ? "Not started yet." : "No stages recorded (an older job).");
  }
  const end = job.finished_at ? new Date(job.finished_at) : new Date();
  return el("ul", { class: "stages", "data-testid": "job-stages" }, job.stages.map((s, i) => {
    const last = i === job.stages.length - 1;
    const until = last ? end : new Date(job.stages[i + 1].at);
    return el("li", {},
      el("span", { class: "time" }, new Date(s.at).toLocaleTimeString()), el("span", { style: "flex:1" }, s.stage),
      el("span", { class: "mono", "data-testid": "stage-duration" }, duration((until - new Date(s.at)) / 1000)),
      el("span", { style: "width:140px" }, progressBar(last ? job.progress : 1, last ? job.state : "succeeded")));
  }));
}

// How often a training job's curves are fetched again while it runs.
const CURVES_EVERY_MS = 10_000;

shell("jobs", async (main) => {
  const id = Number(param("id"));
  const view = el("div");
  let curves = null;
  let files;  // made once the job is done: each render of the page keeps the same videos
  let curvesAt = 0;
  const render = (job) => {
    if (job.kind === "train") {
      curves ??= curvesPanel(`/v1/jobs/${id}/curves`);
      if (FINAL.has(job.state) || Date.now() - curvesAt > CURVES_EVERY_MS) {
        curvesAt = Date.now();
        curves.refresh().catch((e) => showError(curves, e));
      }
    }
    document.title = `Job ${job.id} (${job.state}) · P3DTrack`;
    const links = resultLinks(job.result);
    view.replaceChildren(
      el("h1", {}, `Job ${job.id} · ${job.kind} `, badge(job.state)),
      el("div", { class: "panel" },
        el("div", { class: "controls", style: "padding-top:0" },
          el("strong", { "data-testid": "job-stage" }, job.stage), el("span", { style: "flex:1" }),
          el("span", { class: "mono", "data-testid": "job-progress" }, `${Math.round(job.progress * 100)}%`),
          cancelButton(job, () => api(`/v1/jobs/${id}`).then(render)),
          el("a", { class: "button secondary writes", href: `/web/jobs.html?from=${job.id}` }, "Run again…")),
        progressBar(job.progress, job.state),
        job.error ? el("div", { style: "margin-top:14px" }, el("div", { class: "error", "data-testid": "job-error" }, job.error)) : null),
      ...scoredTogether(job.result),
      ...[curves, FINAL.has(job.state) ? (files ??= jobFiles(job)) : null].filter(Boolean),
      el("div", { class: "row" },
        el("div", { class: "panel grow" }, el("h2", {}, "Stages"), stageList(job)),
        el("div", { class: "panel", style: "width:380px" }, el("h2", {}, "Details"),
          el("dl", { class: "facts" },
            el("dt", {}, "Kind"), el("dd", {}, job.kind),
            el("dt", {}, "Clip"), el("dd", {}, job.clip_id != null ? el("a", { href: `/web/clip.html?id=${job.clip_id}` }, job.clip_id) : "—"),
            el("dt", {}, "Attempts"), el("dd", {}, job.attempts),
            el("dt", {}, "Created"), el("dd", {}, when(job.created_at)),
            el("dt", {}, "Started"), el("dd", {}, when(job.started_at)),
            el("dt", {}, "Finished"), el("dd", {}, when(job.finished_at))),
          el("h2", { style: "margin-top:14px" }, "Parameters"), el("pre", { class: "mono" }, JSON.stringify(job.params, null, 2)),
          job.result ? [el("h2", {}, "Result"), links.length ? el("div", { class: "controls" }, links) : null,
            el("pre", { class: "mono", "data-testid": "job-result" }, JSON.stringify(job.result, null, 2))] : null)));
  };
  main.replaceChildren(view);
  const job = await api(`/v1/jobs/${id}`);
  render(job);
  if (!FINAL.has(job.state)) {
    await streamEvents(`/v1/jobs/${id}/events?interval_s=0.25`, (_type, snapshot) => render(snapshot));
    render(await api(`/v1/jobs/${id}`));
  }
});
