// A clip: its frames played on a canvas with the 2D boxes of the ground truth or of a run drawn over
// them, and a per-track timeline (one row per track, a bar where it is present).
import { api, badge, clipJobLinks, download, el, fmt, param, readOnly, renameButton, rows, shell, showError, when } from "/web/app.js";
import { css, trackColor } from "/web/colors.js";
import { headline } from "/web/metrics.js";

const PREFETCH = 6;
const counted = (n, one, many = `${one}s`) => `${n} ${n === 1 ? one : many}`;

// Boxes come as annotation rows (x1..y2) or track rows; both become {frame, track_id, cls, score, box}.
const normalise = (r) => ({ frame: r.frame, track_id: r.track_id, cls: r.cls ?? "", score: r.score ?? null,
  box: r.box ?? [r.x1, r.y1, r.x2, r.y2], interpolated: r.interpolated ?? false });

function groupByFrame(boxes) {
  const byFrame = new Map();
  for (const b of boxes) (byFrame.get(b.frame) ?? byFrame.set(b.frame, []).get(b.frame)).push(b);
  return byFrame;
}

class Player {
  constructor(clip, canvas) {
    this.clip = clip;
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.frames = new Map();
    this.frame = 0;
    this.speed = 1;
    this.timer = null;
    this.byFrame = new Map();
    this.errors = null;  // frame -> a run's errors in it (errorsBar), drawn over its boxes
    this.chosen = null;  // the track chosen for an edit (editBar), outlined
    this.onPick = null;  // called with the box clicked (or null)
    this.listeners = [];
    canvas.addEventListener("click", (e) => {
      const r = canvas.getBoundingClientRect();
      const [x, y] = [(e.clientX - r.left) * (canvas.width / r.width), (e.clientY - r.top) * (canvas.height / r.height)];
      const area = ({ box: [x1, y1, x2, y2] }) => (x2 - x1) * (y2 - y1);
      const hit = (this.byFrame.get(this.frame) ?? []).filter(({ box: [x1, y1, x2, y2] }) => x >= x1 && x <= x2 && y >= y1 && y <= y2)
        .sort((a, b) => area(a) - area(b))[0];
      this.onPick?.(hit ?? null);
    });
    this.redrawTimeline = null;
    canvas.width = clip.width;
    canvas.height = clip.height;
  }

  setBoxes(boxes) {
    this.byFrame = groupByFrame(boxes);
    this.draw();
  }

  image(frame) {
    if (!this.frames.has(frame) && frame >= 0 && frame < this.clip.num_frames) {
      this.frames.set(frame, api(`/v1/clips/${this.clip.id}/frames/${frame}`, { raw: true })
        .then((r) => r.blob()).then(createImageBitmap).catch(() => null));
    }
    return this.frames.get(frame);
  }

  async seek(frame) {
    this.frame = Math.max(0, Math.min(this.clip.num_frames - 1, frame));
    for (let f = this.frame + 1; f <= this.frame + PREFETCH; f++) this.image(f);
    await this.draw();
    for (const fn of this.listeners) fn(this.frame);
    this.redrawTimeline?.();
  }

  async draw() {
    const frame = this.frame;
    const bitmap = await this.image(frame);
    if (frame !== this.frame) return;
    const { ctx, canvas } = this;
    ctx.fillStyle = "#0b0f17";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (bitmap) ctx.drawImage(bitmap, 0, 0, canvas.width, canvas.height);
    const line = Math.max(2, Math.round(canvas.width / 400));
    ctx.font = `${Math.max(11, Math.round(canvas.width / 90))}px system-ui, sans-serif`;
    ctx.textBaseline = "bottom";
    for (const b of this.byFrame.get(frame) ?? []) {
      const [x1, y1, x2, y2] = b.box;
      const color = trackColor(b.track_id);
      ctx.lineWidth = line;
      ctx.strokeStyle = css(color);
      ctx.setLineDash(b.interpolated ? [3 * line, 2 * line] : []);  // filled between detections, offline
      ctx.strokeRect(x1, y1, x2 - x1, y2 - y1);
      ctx.setLineDash([]);
      const label = `${b.track_id} ${b.cls}${b.score != null ? ` ${b.score.toFixed(2)}` : ""}${b.interpolated ? " (filled)" : ""}`;
      const w = ctx.measureText(label).width + 8;
      const h = parseInt(ctx.font, 10) + 4;
      ctx.fillStyle = css(color, 0.85);
      ctx.fillRect(x1 - line / 2, Math.max(0, y1 - h), w, h);
      ctx.fillStyle = "#000";
      ctx.fillText(label, x1 + 4 - line / 2, Math.max(h, y1) - 2);
      if (b.track_id === this.chosen) {
        ctx.lineWidth = line;
        ctx.strokeStyle = "#fff";
        ctx.strokeRect(x1 - 2 * line, y1 - 2 * line, x2 - x1 + 4 * line, y2 - y1 + 4 * line);
      }
    }
    const errors = this.errors?.get(frame);
    if (errors) {
      const marks = [...errors.misses.map((e) => [e, ERROR_STYLE.miss, `missed #${e.track_id ?? "?"}`]),
        ...errors.false_positives.map((e) => [e, ERROR_STYLE.fp, `false positive #${e.track_id ?? "?"}`]),
        ...errors.switches.map((e) => [e, ERROR_STYLE.switch, `ID switch to #${e.track_id ?? "?"} (${e.kind})`])];
      for (const [{ box: [x1, y1, x2, y2] }, style, label] of marks) {
        ctx.lineWidth = 2 * line;
        ctx.strokeStyle = style.color;
        ctx.setLineDash(style.dash ? [2 * line, 2 * line] : []);
        ctx.strokeRect(x1 - line, y1 - line, x2 - x1 + 2 * line, y2 - y1 + 2 * line);
        ctx.setLineDash([]);
        const w = ctx.measureText(label).width + 8;
        const h = parseInt(ctx.font, 10) + 4;
        ctx.fillStyle = style.color;
        ctx.fillRect(x1 - line, Math.min(canvas.height - h, y2 + line), w, h);
        ctx.fillStyle = "#fff";
        ctx.fillText(label, x1 + 4 - line, Math.min(canvas.height, y2 + line + h) - 2);
      }
    }
  }

  toggle() {
    if (this.timer) { clearTimeout(this.timer); this.timer = null; return false; }
    const tick = async () => {
      const next = this.frame + 1 >= this.clip.num_frames ? 0 : this.frame + 1;
      const started = performance.now();
      await this.seek(next);
      const wait = Math.max(0, 1000 / ((this.clip.fps || 10) * this.speed) - (performance.now() - started));
      if (this.timer) this.timer = setTimeout(tick, wait);
    };
    this.timer = setTimeout(tick, 0);
    return true;
  }
}

// One row per track: bars over the frames where it is present; click to seek.
function trackTimeline(player, boxes) {
  const tracks = new Map();
  for (const b of boxes) {
    const t = tracks.get(b.track_id) ?? { id: b.track_id, cls: b.cls, frames: [], scores: [] };
    t.frames.push(b.frame);
    if (b.score != null) t.scores.push(b.score);
    tracks.set(b.track_id, t);
  }
  const list = [...tracks.values()].sort((a, b) => Math.min(...a.frames) - Math.min(...b.frames) || a.id - b.id);
  const rowH = 14, labelW = 120, n = player.clip.num_frames;
  const canvas = el("canvas", { class: "timeline", "data-testid": "track-timeline" });
  const detail = el("div", { class: "muted", "data-testid": "track-detail" },
    list.length ? `${counted(list.length, "track")} — click a row for details, anywhere to seek.` : "No tracks on this clip.");
  const draw = () => {
    const width = canvas.clientWidth || 900;
    canvas.width = width * devicePixelRatio;
    canvas.height = Math.max(1, list.length * rowH + 6) * devicePixelRatio;
    canvas.style.height = `${list.length * rowH + 6}px`;
    const ctx = canvas.getContext("2d");
    ctx.scale(devicePixelRatio, devicePixelRatio);
    ctx.font = "11px system-ui, sans-serif";
    ctx.textBaseline = "middle";
    const x = (f) => labelW + ((width - labelW - 8) * f) / Math.max(1, n);
    list.forEach((t, i) => {
      const y = 3 + i * rowH;
      ctx.fillStyle = "#6b7280";
      ctx.fillText(`#${t.id} ${t.cls}`, 6, y + rowH / 2);
      ctx.fillStyle = css(trackColor(t.id));
      for (const f of t.frames) ctx.fillRect(x(f), y + 2, Math.max(1, x(f + 1) - x(f)), rowH - 4);
    });
    ctx.fillStyle = ERROR_STYLE.miss.color;  // the frames where the run errs (errorsBar), along the top
    for (const f of player.errors?.keys() ?? []) ctx.fillRect(x(f), 0, Math.max(2, x(f + 1) - x(f)), 3);
    ctx.fillStyle = "#111827";
    ctx.fillRect(x(player.frame), 0, 1.5, list.length * rowH + 6);
  };
  canvas.addEventListener("click", (e) => {
    const r = canvas.getBoundingClientRect();
    const i = Math.floor((e.clientY - r.top - 3) / rowH);
    const width = r.width;
    if (e.clientX - r.left > labelW) player.seek(Math.floor(((e.clientX - r.left - labelW) / (width - labelW - 8)) * n));
    const t = list[i];
    if (!t) return;
    const mean = t.scores.length ? t.scores.reduce((a, b) => a + b, 0) / t.scores.length : null;
    detail.textContent = `Track #${t.id} (${t.cls || "no class"}): ${t.frames.length} frames, ` +
      `${Math.min(...t.frames)}–${Math.max(...t.frames)}` + (mean != null ? `, mean score ${mean.toFixed(2)}` : "");
  });
  player.redrawTimeline = draw;
  requestAnimationFrame(draw);
  return el("div", {}, canvas, el("div", { style: "margin-top:8px" }, detail));
}

// How the errors of a run are drawn: a true box it misses dashed, its false positives and ID switches solid.
const ERROR_STYLE = { miss: { color: "#dc2626", dash: true }, fp: { color: "#dc2626", dash: false },
  switch: { color: "#d97706", dash: false } };

// Where a run errs against the clip's labels, as its latest evaluate job found (`GET /v1/runs/{id}/errors`):
// drawn over the frames while the box is ticked, counted, and stepped through error by error.
async function errorsBar(player, run) {
  if (!run.metrics?.errors) {
    return el("div", { class: "controls muted", "data-testid": "run-errors" }, "Where this run errs shows once it is evaluated. ",
      el("a", { class: "button secondary writes", href: `/web/jobs.html?kind=evaluate&run_id=${run.id}` }, "Evaluate…"));
  }
  const found = await api(`/v1/runs/${run.id}/errors`);
  const byFrame = new Map(found.frames.map((f) => [f.frame, f]));
  const frames = found.frames.map((f) => f.frame);
  const show = el("input", { type: "checkbox", checked: true, "aria-label": "Show errors", onchange: () => {
    player.errors = show.checked ? byFrame : null;
    player.draw();
    player.redrawTimeline?.();
  } });
  const step = (forward) => {
    const next = forward ? frames.find((f) => f > player.frame) : frames.findLast((f) => f < player.frame);
    if (next !== undefined) player.seek(next);
  };
  player.errors = byFrame;
  const { FN, FP, IDSW } = found.counts;
  return el("div", { class: "controls", "data-testid": "run-errors" },
    el("label", {}, show, " Errors against the labels:"),
    el("span", { "data-testid": "error-counts" }, `${FN} missed · ${counted(FP, "false positive")} · ${counted(IDSW, "ID switch", "ID switches")} `
      + `in ${counted(frames.length, "frame")}`),
    el("span", { class: "muted" }, `(evaluate job ${found.job_id}, ${found.protocol}, IoU ${found.iou})`),
    el("button", { class: "secondary", disabled: !frames.length || null, onclick: () => step(false) }, "‹ Previous error"),
    el("button", { class: "secondary", disabled: !frames.length || null, onclick: () => step(true) }, "Next error ›"));
}

// Corrections of a run's tracks (POST /v1/runs/{id}/edits): a click on a box chooses its track, which then
// merges into another, splits from this frame on, takes a class, or goes (its box here, or all of it);
// and the run's tracks, once right, become the clip's labels. `reload` shows the run again after an edit.
function editBar(player, run, clip, boxes, reload, message) {
  const chosen = el("span", { "data-testid": "chosen-track" }, "Click a box to choose its track.");
  const into = el("select", { "aria-label": "Merge into" });
  const cls = el("input", { type: "text", "aria-label": "Class", style: "width:110px" });
  const ids = [...new Set(boxes.map((b) => b.track_id))].sort((a, b) => a - b);
  const actions = el("span", { class: "controls", style: "display:none" });
  const send = async (change, question) => {
    if (question && !confirm(question)) return;
    try { await api(`/v1/runs/${run.id}/edits`, { method: "POST", body: { track_id: player.chosen, ...change } }); }
    catch (error) { showError(message, error); return; }
    run.metrics = null;  // the server dropped them: they no longer hold
    await reload();
  };
  const pick = (box) => {
    player.chosen = box?.track_id ?? null;
    actions.style.display = box ? "" : "none";
    chosen.textContent = box ? `Track #${box.track_id} (${box.cls || "no class"}):` : "Click a box to choose its track.";
    into.replaceChildren(...ids.filter((i) => i !== player.chosen).map((i) => el("option", { value: i }, `#${i}`)));
    if (box) cls.value = box.cls;
    player.draw();
  };
  player.onPick = pick;
  pick((player.byFrame.get(player.frame) ?? []).find((b) => b.track_id === player.chosen) ?? null);
  const button = (label, onclick) => el("button", { class: "secondary", onclick }, label);
  actions.append(
    button("Merge into", () => send({ op: "merge", into: Number(into.value) })), into,
    button("Split from this frame", () => send({ op: "split", from_frame: player.frame })),
    button("Set class", () => send({ op: "class", cls: cls.value.trim() })), cls,
    button("Delete its box here", () => send({ op: "delete", frame_from: player.frame, frame_to: player.frame })),
    el("button", { class: "danger", onclick: () => send({ op: "delete" }, `Delete track #${player.chosen} from run ${run.id}?`) },
      "Delete track"));
  const asLabels = button("Use as the clip's labels", async () => {
    if (!confirm(`Replace clip ${clip.id}'s ${clip.num_annotations} labels with run ${run.id}'s tracks?`)) return;
    try {
      const form = new FormData();
      form.append("file", await (await api(`/v1/runs/${run.id}/export?format=json`, { raw: true })).blob(), `run-${run.id}.json`);
      await api(`/v1/clips/${clip.id}/annotations`, { method: "PUT", body: form });
      location.reload();
    } catch (error) { showError(message, error); }
  });
  const copy = button("Edit a copy", async () => {
    try {
      const made = await api(`/v1/runs/${run.id}/copy`, { method: "POST" });
      location.href = `/web/clip.html?id=${clip.id}&run=${made.id}`;
    } catch (error) { showError(message, error); }
  });
  copy.title = "A new run with these boxes, to correct while this one stays as the tracker left it";
  return el("div", { class: "controls writes", "data-testid": "run-edits" }, el("strong", {}, "Correct:"), chosen, actions,
    el("span", { style: "flex:1" }), copy, asLabels);
}

// The clip's runs with their headline figures (once evaluated).
function runList(runs) {
  if (!runs.length) return el("div", { class: "muted" }, "No runs yet.");
  return el("ul", { "data-testid": "clip-runs" }, runs.map((r) => {
    const [hota, mota, idf1] = headline(r);
    return el("li", {}, el("a", { href: `/web/run.html?id=${r.id}` }, `Run ${r.id}`), " ",
      el("span", { class: "muted" }, `${when(r.created_at)}${hota === "—" ? "" : ` · HOTA ${hota} · MOTA ${mota} · IDF1 ${idf1}`}`));
  }));
}

async function runBoxes(runId, numFrames) {
  return rows(await api(`/v1/runs/${runId}/tracks?frame_from=0&frame_to=${numFrames - 1}`)).map(normalise);
}

// A file that replaces one of the clip's (its labels, its detections) with PUT `path`: a refused file
// names its line and field and keeps the old one. The page reloads on success, to show the new one.
function replaceFile(what, path, accept, message) {
  const file = el("input", { type: "file", accept, "aria-label": `${what} file` });
  const status = el("span", { class: "muted", "data-testid": `${what.toLowerCase()}-status` });
  const upload = el("button", { class: "secondary", onclick: async () => {
    if (!file.files.length) { status.textContent = "Choose a file first."; return; }
    const form = new FormData();
    form.append("file", file.files[0]);
    try {
      const done = await api(path, { method: "PUT", body: form });
      status.textContent = `Replaced with ${done.count} ${what.toLowerCase()}.`;
      setTimeout(() => location.reload(), 600);
    } catch (error) { showError(message, error); status.textContent = `Not replaced: the old ${what.toLowerCase()} stay.`; }
  } }, `Replace ${what.toLowerCase()}`);
  return [el("div", { class: "controls writes" }, file, upload), status];
}

// The clip's labels as files (CVAT's MOT 1.1 zip among them) and corrected ones uploaded in their place
// (KITTI label_02, MOT gt.txt, JSON, or CVAT's export zip).
function labelsBox(clip, message) {
  return el("div", {},
    el("div", { class: "controls" }, [["json", "json"], ["kitti", "txt"], ["mot", "txt"], ["cvat", "zip"]].map(([f, ext]) =>
      el("button", { class: "secondary", onclick: () => download(`/v1/clips/${clip.id}/annotations?format=${f}`,
        `clip${clip.id}-labels.${ext}`).catch((e) => showError(message, e)) }, f.toUpperCase()))),
    ...replaceFile("Labels", `/v1/clips/${clip.id}/annotations`, ".txt,.json,.zip", message));
}

// Any detector's detections of the clip (DETS.csv), which a track job without a model links.
function detectionsBox(clip, message) {
  const held = clip.meta?.detections;
  return el("div", {},
    el("div", { class: "muted", "data-testid": "detections-held" }, held
      ? `${held.count} detections in ${held.frames} frames (${held.file}${held.classes?.length ? `; ${held.classes.join(", ")}` : ""})`
      : readOnly() ? "None." : "None: upload a DETS.csv (frame,x1,y1,x2,y2,score[,class][,X,Y,Z][,e0..eN])."),
    held ? el("div", { class: "controls writes" }, el("a", { class: "button secondary", href: `/web/jobs.html?kind=track&clip_id=${clip.id}` },
      "Track them…")) : null,
    ...replaceFile("Detections", `/v1/clips/${clip.id}/detections`, ".csv", message));
}

// The clip's latest jobs listed beside it (its pseudo-labels, tracks, the trainings on it, its runs' renders):
// enough to see where it stands.
const CLIP_JOBS = 10;

shell("clips", async (main) => {
  const id = Number(param("id"));
  const clip = await api(`/v1/clips/${id}`);
  const title = el("h1", { style: "margin:0" });
  const named = (name) => { title.textContent = name; document.title = `${name} · P3DTrack`; };
  named(clip.name);
  const runs = rows(await api(`/v1/runs?clip_id=${id}`).catch(() => [])).filter((r) => r.clip_id === id);
  const jobs = rows(await api(`/v1/jobs?clip_id=${id}&limit=${CLIP_JOBS}`));
  const gt = rows(await api(`/v1/clips/${id}/annotations`)).map(normalise);

  const canvas = el("canvas", { "data-testid": "frame-canvas" });
  const player = new Player(clip, canvas);
  const slider = el("input", { type: "range", min: 0, max: Math.max(0, clip.num_frames - 1), value: 0,
    "aria-label": "Frame", oninput: () => player.seek(Number(slider.value)) });
  const counter = el("span", { class: "mono", "data-testid": "frame-counter" });
  const play = el("button", { onclick: () => { play.textContent = player.toggle() ? "Pause" : "Play"; } }, "Play");
  const speed = el("select", { "aria-label": "Speed", onchange: () => { player.speed = Number(speed.value); } },
    [0.25, 0.5, 1, 2, 4].map((s) => el("option", { value: s, selected: s === 1 }, `${s}×`)));
  player.listeners.push((f) => { slider.value = f; counter.textContent = `${f + 1} / ${clip.num_frames}`; });

  const wanted = Number(param("run"));
  const source = el("select", { "aria-label": "Boxes", "data-testid": "box-source" },
    el("option", { value: "gt" }, `Ground truth (${gt.length} boxes)`),
    runs.map((r) => el("option", { value: r.id, selected: r.id === wanted }, `Run ${r.id}`)));
  const timelineBox = el("div");
  const errorsBox = el("div");
  const editBox = el("div");
  const runsBox = el("div", {}, runList(runs));
  const message = el("div");
  const useSource = async () => {
    try {
      const run = runs.find((r) => String(r.id) === source.value);
      const boxes = run ? await runBoxes(run.id, clip.num_frames) : gt;
      player.errors = null;
      errorsBox.replaceChildren(run && clip.num_annotations ? await errorsBar(player, run) : "");
      player.setBoxes(boxes);
      if (!run) player.chosen = player.onPick = null;
      editBox.replaceChildren(run ? editBar(player, run, clip, boxes, useSource, message) : "");
      runsBox.replaceChildren(runList(runs));  // an edit drops the run's figures
      timelineBox.replaceChildren(trackTimeline(player, boxes));
      message.replaceChildren();
    } catch (error) { showError(message, error); }
  };
  source.addEventListener("change", useSource);

  const viewerTarget = () => (source.value === "gt" ? `clips/${id}` : `runs/${source.value}`);
  const viewerButtons = el("div", { class: "controls" },
    el("button", { class: "secondary", onclick: async () => {
      try {
        const live = await api(`/v1/viewer/${viewerTarget()}/live`, { method: "POST" });
        window.open(live.url, "_blank");
      } catch (error) { showError(message, error); }
    } }, "Open 3D viewer"),
    el("button", { class: "secondary", onclick: () => {
      const target = viewerTarget();
      download(`/v1/viewer/${target}/scene.html`, `${target.replace("/", "-")}-3d.html`).catch((e) => showError(message, e));
    } }, "Download 3D scene (HTML)"));

  main.replaceChildren(
    el("div", { class: "controls", style: "padding-top:0" }, title, badge(clip.status),
      renameButton(`clip ${clip.id}`, `/v1/clips/${clip.id}`, clip.name, (renamed) => named(renamed.name))),
    el("div", { class: "row" },
      el("div", { class: "grow" },
        el("div", { class: "panel" },
          el("div", { class: "player" }, canvas),
          el("div", { class: "controls" }, play, slider, counter, speed, source), errorsBox, editBox),
        message,
        el("div", { class: "panel" }, el("h2", {}, "Tracks"), timelineBox)),
      el("div", { class: "panel", style: "width:300px" }, el("h2", {}, "Details"),
        el("dl", { class: "facts" },
          el("dt", {}, "Clip"), el("dd", { class: "mono" }, clip.id),
          el("dt", {}, "Source"), el("dd", {}, clip.source_kind),
          el("dt", {}, "Frames"), el("dd", {}, clip.num_frames),
          el("dt", {}, "Size"), el("dd", {}, `${clip.width}×${clip.height}`),
          el("dt", {}, "FPS"), el("dd", {}, fmt(clip.fps, 1)),
          el("dt", {}, "Labels"), el("dd", {}, clip.num_annotations),
          el("dt", {}, "Poses"), el("dd", {}, clip.has_poses ? "yes" : "no"),
          el("dt", {}, "Cameras"), el("dd", {}, (clip.cameras ?? []).map((c) => c.name).join(", ") || "—"),
          el("dt", {}, "Created"), el("dd", {}, when(clip.created_at))),
        el("h2", { style: "margin-top:16px" }, "Labels"), labelsBox(clip, message),
        el("h2", { style: "margin-top:16px" }, "Detections"), detectionsBox(clip, message),
        el("h2", { style: "margin-top:16px" }, "Jobs"),
        clipJobLinks([clip.id], "one"),
        jobs.length ? el("ul", { "data-testid": "clip-job-list" }, jobs.map((j) => el("li", {},
          el("a", { href: `/web/job.html?id=${j.id}` }, `Job ${j.id}`), ` ${j.kind} `, badge(j.state), " ",
          el("span", { class: "muted" }, when(j.created_at))))) : "",
        jobs.length ? el("a", { href: `/web/jobs.html?clip=${clip.id}` }, jobs.length < CLIP_JOBS ? "On the jobs page…"
          : "All its jobs…") : "",
        el("h2", { style: "margin-top:16px" }, "3D"), viewerButtons,
        el("h2", { style: "margin-top:16px" }, "Runs"), runsBox)));
  await useSource();
  await player.seek(0);
});
