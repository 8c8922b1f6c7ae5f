// The new-job form, built from each job kind's params schema (GET /v1/jobs/kinds), so that a new kind or
// parameter needs no page change: one field per parameter, the team's clips, runs and models offered by
// name where a parameter takes their ids, defaults shown, and a link from other pages prefills it
// (`jobs.html?kind=track&clip_id=3`, or `jobs.html?from=J`: job J's kind and parameters, to run it again).
// A kind that works on one clip takes several: one job each, with the same parameters (POST /v1/jobs/batch).
// A train job's labels are chosen per clip among that clip's pseudo-label jobs.
import { api, el, newestAnd, rows, showError, teamModels, when } from "/web/app.js";

// Parameters that take the id of one of the team's rows, and which list they come from.
const PICKS = { clip_id: "clips", clip_ids: "clips", run_id: "runs", run_ids: "runs", model_version_id: "models",
  init_model_version_id: "models" };
// The kinds in the order of the loop (labels, a network, tracks, scores), any other kind after them.
const FLOW = ["pseudolabel", "train", "track", "evaluate"];
const rank = (kind) => (FLOW.includes(kind) ? FLOW.indexOf(kind) : FLOW.length);

// `X | None` comes as anyOf [X, null]: the field is X, and may be left empty.
function unwrap(spec) {
  const options = (spec.anyOf ?? []).filter((s) => s.type !== "null");
  return options.length === 1 ? { ...spec, ...options[0], nullable: true } : spec;
}

// The newest finished pseudo-label jobs the train form offers; a chosen clip with none among them asks the
// API for its own.
const LABEL_JOBS = 1000;

// Finished pseudo-label jobs as each clip's choices: [job id, what it labelled], newest first.
function labelsByClip(jobs) {
  const into = new Map();
  for (const j of jobs) {
    const text = `job ${j.id} · ${j.params.feature}, ${j.params.center} · ${j.result?.labels ?? "?"} labels · ${when(j.finished_at)}`;
    into.set(j.clip_id, [...(into.get(j.clip_id) ?? []), [j.id, text]]);
  }
  return into;
}

// The team's rows a parameter may pick, with those the preset names however old they are.
async function choices(preset) {
  const named = (what) => Object.keys(PICKS).filter((name) => PICKS[name] === what).flatMap((name) => list(preset.get(name)));
  const [clips, runs, models, labels] = await Promise.all([newestAnd("/v1/clips", "clip_id", named("clips")),
    newestAnd("/v1/runs", "run_id", named("runs")), teamModels(),
    api(`/v1/jobs?kind=pseudolabel&state=succeeded&limit=${LABEL_JOBS}`)]);
  return {
    clips: clips.map((c) => [c.id, `${c.id} · ${c.name} (${c.num_frames} frames)`]),
    runs: runs.map((r) => [r.id, `${r.id} · ${r.source}${r.clip_id != null ? ` of clip ${r.clip_id}` : ""}`]),
    models: models.map((m) => [m.id, `${m.id} · ${m.name}`]),
    labelJobs: labelsByClip(rows(labels)),
    labelsComplete: rows(labels).length < LABEL_JOBS,  // else a clip missing from labelJobs is asked for by itself
  };
}

// A list from the schema's default, an earlier job's parameter or the page's URL (`clip_ids=3,4`).
const list = (value) => (typeof value === "string" ? value.split(",").filter(Boolean)
  : Array.isArray(value) ? value : value == null ? [] : [value]);
const option = (value, label, selected) => el("option", { value: String(value), selected: selected || null }, label);

// The chosen ids of a multiple select, in the list's order.
const chosen = (select) => [...select.selectedOptions].map((o) => Number(o.value));

// A train job's labels: per chosen clip, its latest labels or one of its pseudo-label jobs. The list follows
// the clips' select (clip_ids), and an earlier job's choice is kept clip by clip. Unless `complete`, a clip
// `labelJobs` lacks has its own fetched.
function labelChoice(clipSelect, labelJobs, complete, earlierClips, earlier) {
  const wanted = new Map(list(earlierClips).map((c, i) => [Number(c), list(earlier)[i]]));
  const box = el("div", { class: "per-clip", "data-field": "pseudolabel_job_ids" });
  let selects = [];
  const asked = new Set();
  const render = () => {
    const clips = chosen(clipSelect);
    for (const clip of clips.filter((c) => !complete && !labelJobs.has(c) && !asked.has(c))) {
      asked.add(clip);
      api(`/v1/jobs?kind=pseudolabel&state=succeeded&clip_id=${clip}&limit=100`).then((jobs) => {
        labelJobs.set(clip, labelsByClip(rows(jobs)).get(clip) ?? []);
        render();
      }).catch(() => labelJobs.set(clip, []));
    }
    selects = clips.map((clip) => {
      const keep = selects.find((s) => s.dataset.clip === String(clip))?.value ?? String(wanted.get(clip) ?? "");
      return el("select", { "aria-label": `labels of clip ${clip}`, "data-clip": clip },
        option("", "latest labels"), (labelJobs.get(clip) ?? []).map(([id, text]) => option(id, text, String(id) === keep)));
    });
    box.replaceChildren(...(clips.length ? clips.flatMap((clip, i) => [el("span", {}, `clip ${clip}`), selects[i]])
      : [el("span", { class: "muted" }, "choose clips first")]));
  };
  clipSelect.addEventListener("change", render);
  render();
  return [box, () => (selects.every((s) => s.value === "") ? undefined
    : selects.map((s) => (s.value === "" ? null : Number(s.value))))];
}

// A multiple select of the team's rows with a box that finds them by their label (hundreds of clips do not
// fit a list), All (the rows shown, once some are found) and how many are chosen.
function pickList(select, what, name) {
  const find = el("input", { type: "search", placeholder: `Find ${what}`, "aria-label": `Find ${what}` });
  const count = el("span", { class: "muted", "data-testid": `chosen-${name}` });
  const all = el("button", { type: "button", class: "secondary", onclick: () => {
    [...select.options].forEach((o) => { o.selected = !o.hidden; });
    select.dispatchEvent(new Event("change"));
  } });
  const update = () => {
    const shown = [...select.options].filter((o) => !o.hidden).length;
    all.textContent = find.value.trim() ? `All ${shown} shown` : `All ${what}`;
    count.textContent = `${chosen(select).length} of ${select.options.length} chosen`;
  };
  find.addEventListener("input", () => {
    const words = find.value.trim().toLowerCase();
    for (const o of select.options) o.hidden = Boolean(words) && !o.textContent.toLowerCase().includes(words);
    update();
  });
  select.addEventListener("change", update);
  update();
  return el("span", { class: "pick" }, el("span", { class: "stack" }, find, select), el("span", { class: "stack" }, all, count));
}

// One parameter's control and how to read it: undefined leaves the parameter to its default. `form` holds
// the controls made so far (a later one may follow an earlier one) and the preset parameters.
function field(name, spec, required, picks, preset, form) {
  const id = `param-${name}`;
  const given = preset ?? spec.default;
  if (name === "pseudolabel_job_ids" && form.controls.clip_ids) {
    return labelChoice(form.controls.clip_ids, picks.labelJobs, picks.labelsComplete, form.preset.get("clip_ids"), given);
  }
  if (PICKS[name]) {
    const batch = name === "clip_id";
    const multiple = spec.type === "array" || batch;
    const wanted = new Set(list(given).map(String));
    if (batch && required && !wanted.size && picks.clips.length) wanted.add(String(picks.clips[0][0]));
    const select = el("select", { id, multiple: multiple || null, size: multiple ? 6 : null },
      multiple || (required && picks[PICKS[name]].length) ? [] : [option("", `(${required ? `no ${PICKS[name]} yet` : "none"})`)],
      picks[PICKS[name]].map(([value, label]) => option(value, label, wanted.has(String(value)))));
    if (!multiple) return [select, () => (select.value === "" ? undefined : Number(select.value))];
    const read = () => (chosen(select).length || required ? chosen(select) : undefined);  // none: the default
    return [pickList(select, PICKS[name], name), read, select];
  }
  if (spec.enum) {
    const select = el("select", { id }, spec.nullable ? [option("", "(none)")] : [],
      spec.enum.map((v) => option(v, v, v === given)));
    return [select, () => (select.value === "" ? undefined : select.value)];
  }
  if (spec.type === "array" && spec.items?.enum) {
    const ticked = new Set(list(given));
    const boxes = spec.items.enum.map((v) => el("input", { type: "checkbox", value: v, checked: ticked.has(v) || null }));
    return [el("span", { class: "checks", "data-field": name }, spec.items.enum.map((v, i) => el("label", {}, boxes[i], ` ${v}`))),
      () => boxes.filter((b) => b.checked).map((b) => b.value)];
  }
  if (spec.type === "boolean") {
    const box = el("input", { type: "checkbox", id, checked: given === true || given === "true" || null });
    return [box, () => box.checked];
  }
  if (spec.type === "integer" || spec.type === "number") {
    const input = el("input", { type: "number", id, value: given ?? "", step: spec.type === "integer" ? 1 : "any" });
    return [input, () => (input.value === "" ? undefined : Number(input.value))];
  }
  if (spec.type === "string") {
    const input = el("input", { type: "text", id, value: given ?? "" });
    return [input, () => (input.value === "" ? undefined : input.value)];
  }
  if (spec.type === "array" && spec.items?.type === "string") {
    const input = el("input", { type: "text", id, value: list(given).join(", "), placeholder: "comma-separated" });
    return [input, () => input.value.split(",").map((v) => v.trim()).filter(Boolean)];
  }
  const text = el("textarea", { id, rows: 2, placeholder: JSON.stringify(spec.default ?? {}) },
    preset == null || typeof preset === "string" ? preset : JSON.stringify(preset));
  return [text, () => {
    if (!text.value.trim()) return undefined;
    try { return JSON.parse(text.value); } catch (error) { throw new Error(`field '${name}': not JSON (${error.message})`); }
  }];
}

const BATCH_HELP = "several clips: one job each, with these parameters (Ctrl- or Shift-click)";

function paramsForm(schema, picks, preset) {
  const required = new Set(schema.required ?? []);
  const readers = {};
  const form = { controls: {}, preset };
  const grid = el("div", { class: "fields" }, Object.entries(schema.properties ?? {}).flatMap(([name, raw]) => {
    const spec = unwrap(raw);
    const [control, read, input] = field(name, spec, required.has(name), picks, preset.get(name) ?? undefined, form);
    readers[name] = read;
    form.controls[name] = input ?? control;
    return [el("label", { for: `param-${name}` }, name, required.has(name) ? " *" : ""), control,
      el("span", { class: "muted" }, spec.description ?? (name === "clip_id" ? BATCH_HELP : ""))];
  }));
  const read = () => Object.fromEntries(Object.entries(readers).map(([name, r]) => [name, r()]).filter(([, v]) => v !== undefined));
  return [grid, read];
}

// Submit the form's job: one opens its page; one per clip stays here, lists them and calls `onSubmitted`.
async function submitJobs(kind, params, message, onSubmitted) {
  const clips = params.clip_id;
  if (!Array.isArray(clips) || clips.length < 2) {
    const job = await api("/v1/jobs", { method: "POST", body: { kind, params: { ...params, clip_id: Array.isArray(clips) ? clips[0] : clips } } });
    location.href = `/web/job.html?id=${job.id}`;
    return;
  }
  delete params.clip_id;
  const jobs = await api("/v1/jobs/batch", { method: "POST", body: { kind, params, clip_ids: clips } });
  message.replaceChildren(el("div", { class: "notice", "data-testid": "submitted" }, `Submitted ${jobs.length} ${kind} jobs: `,
    ...jobs.flatMap((j, i) => [i ? ", " : "", el("a", { href: `/web/job.html?id=${j.id}` }, `job ${j.id} (clip ${j.clip_id})`)])));
  await onSubmitted();
}

// The panel: a kind (of `kinds`, GET /v1/jobs/kinds), its parameters, and Submit, which opens the new job's
// page (or, for several clips, lists the new jobs and calls `onSubmitted`).
export async function newJobPanel(query, kinds, onSubmitted) {
  const earlier = query.get("from") ? await api(`/v1/jobs/${query.get("from")}`) : null;
  const preset = earlier ? new Map(Object.entries(earlier.params)) : query;
  const picks = await choices(preset);
  const wanted = earlier ? earlier.kind : query.get("kind");
  const kind = el("select", { "aria-label": "Job kind", "data-testid": "job-kind" },
    [...kinds].sort((a, b) => rank(a.kind) - rank(b.kind)).map((k) => option(k.kind, k.kind, k.kind === wanted)));
  const params = el("div");
  const message = el("div");
  let read = () => ({});
  const show = () => {
    const schema = kinds.find((k) => k.kind === kind.value).params_schema;
    const [grid, reader] = paramsForm(schema, picks, kind.value === wanted ? preset : new Map());
    params.replaceChildren(grid);
    read = reader;
  };
  kind.addEventListener("change", show);
  show();
  const submit = el("button", { type: "submit" }, "Submit job");
  const form = el("form", { "data-testid": "new-job", onsubmit: async (event) => {
    event.preventDefault();
    submit.disabled = true;
    try {
      await submitJobs(kind.value, read(), message, onSubmitted);
    } catch (error) {
      showError(message, error);
    }
    submit.disabled = false;
  } }, el("div", { class: "controls" }, el("label", {}, "Kind "), kind), params,
  el("div", { class: "controls" }, submit), message);
  return el("details", { class: "panel writes", open: wanted ? true : null },
    el("summary", {}, el("h2", { style: "display:inline" }, "New job")), form);
}
