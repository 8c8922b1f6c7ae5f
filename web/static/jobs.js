// Jobs: a new job (pseudo-label, train, track, evaluate; one per clip for several clips), every job of the
// team with its live progress (narrowed to a kind, a state or one clip's: `?clip=`, a page at a time:
// `?offset=`); cancel the unfinished ones, one or all listed.
import { api, badge, el, listPage, pageOffset, pager, param, progressBar, setQuery, shell, showError, when } from "/web/app.js";
import { newJobPanel } from "/web/job-form.js";
import { FINAL, cancelButton } from "/web/job-actions.js";

// The list is polled while a job runs, so it asks for fewer rows than the other pages.
const POLL_MS = 1500;
const JOB_LIMIT = 200;

// What a job works on, as links: its one clip or a train job's clips, else its runs (render, evaluate).
function subjectOf(job) {
  const clips = job.clip_id != null ? [job.clip_id] : job.params?.clip_ids ?? [];
  const runs = clips.length ? [] : [job.params?.run_id, ...(job.params?.run_ids ?? [])].filter((r) => r != null);
  const links = [...clips.map((c) => [`/web/clip.html?id=${c}`, String(c)]), ...runs.map((r) => [`/web/run.html?id=${r}`, `run ${r}`])];
  return links.length ? links.flatMap(([href, text], i) => [i ? ", " : "", el("a", { href, onclick: (e) => e.stopPropagation() }, text)]) : "—";
}

function jobTable(jobs, refresh) {
  if (!jobs.length) return el("div", { class: "empty" }, "No jobs yet: submit one above, with POST /v1/jobs or with the CLI.");
  return el("table", { class: "data", "data-testid": "job-table" },
    el("thead", {}, el("tr", {}, ["ID", "Kind", "On", "State", "Progress", "Stage", "Created", "Finished", ""]
      .map((h) => el("th", {}, h)))),
    el("tbody", {}, jobs.map((j) => el("tr", { class: "link", "data-job": j.id,
      onclick: () => { location.href = `/web/job.html?id=${j.id}`; } },
    el("td", { class: "mono" }, j.id), el("td", {}, j.kind),
    el("td", {}, subjectOf(j)),
    el("td", {}, badge(j.state)),
    el("td", { style: "width:160px" }, progressBar(j.progress, j.state)),
    el("td", {}, j.state === "failed" ? el("span", { style: "color:var(--bad)" }, j.error || j.stage) : j.stage),
    el("td", { class: "muted" }, when(j.created_at)), el("td", { class: "muted" }, when(j.finished_at)),
    el("td", {}, cancelButton(j, refresh))))));
}

shell("jobs", async (main) => {
  const state = el("select", { "aria-label": "State" },
    ["", "queued", "running", "succeeded", "failed", "cancelled"].map((s) => el("option", { value: s }, s || "all states")));
  const kinds = await api("/v1/jobs/kinds");  // the list's filter and the form's schemas
  const kind = el("select", { "aria-label": "Kind" },
    ["", ...kinds.map((k) => k.kind).sort()].map((k) => el("option", { value: k }, k || "all kinds")));
  const list = el("div", {}, el("div", { class: "empty" }, "Loading…"));
  let timer = null;
  let unfinished = [];
  let offset = pageOffset();
  let clip = param("clip") ?? "";  // one clip's jobs (its pseudo-labels, tracks), from the clip page
  const clipFilter = el("button", { class: "secondary", title: "Show every clip's jobs", onclick: () => {
    clip = "";
    offset = 0;
    clipFilter.style.display = "none";
    setQuery({ clip, offset });
    refresh();
  } }, `clip ${clip} ×`);
  clipFilter.style.display = clip ? "" : "none";
  const cancelAll = el("button", { class: "danger writes", style: "display:none", onclick: async () => {
    if (!confirm(`Cancel the ${unfinished.length} unfinished jobs listed?`)) return;
    try { await api("/v1/jobs/cancel", { method: "POST", body: { job_ids: unfinished.map((j) => j.id) } }); }
    catch (error) { alert(`The jobs were not cancelled: ${error.message}`); }
    await refresh();
  } });
  const refresh = async () => {
    clearTimeout(timer);
    try {
      const query = new URLSearchParams(Object.entries({ state: state.value, kind: kind.value, clip_id: clip })
        .filter(([, v]) => v));
      const page = await listPage(`/v1/jobs?limit=${JOB_LIMIT}&offset=${offset}&${query}`);
      const jobs = page.items;
      list.replaceChildren(pager(page, "jobs", JOB_LIMIT, offset, (to) => { offset = to; setQuery({ offset }); refresh(); }),
        jobTable(jobs, refresh));
      unfinished = jobs.filter((j) => !FINAL.has(j.state));
      cancelAll.textContent = `Cancel ${unfinished.length} unfinished`;
      cancelAll.style.display = unfinished.length > 1 ? "" : "none";
      if (unfinished.length) timer = setTimeout(refresh, POLL_MS);
    } catch (error) { showError(list, error); }
  };
  [state, kind].forEach((f) => f.addEventListener("change", () => { offset = 0; setQuery({ offset }); refresh(); }));
  main.replaceChildren(el("h1", {}, "Jobs"), await newJobPanel(new URLSearchParams(location.search), kinds, refresh),
    el("div", { class: "panel" }, el("div", { class: "controls", style: "padding-top:0" }, el("h2", { style: "margin:0" },
      "All jobs"), el("span", { style: "flex:1" }), cancelAll, clipFilter, kind, state), list));
  await refresh();
});
