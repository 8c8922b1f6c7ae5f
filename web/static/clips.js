// Clips: the team's clips, an upload form with progress, deletion, and jobs on all the clips at once.
import { api, authHeaders, badge, clipJobLinks, deleteButton, el, fmt, rows, shell, showError, when, ApiError } from "/web/app.js";

function uploadForm(onDone) {
  const file = el("input", { type: "file", name: "file", required: true, accept: ".mp4,.avi,.mkv,.mov,.zip",
    "data-testid": "upload-file" });
  const name = el("input", { type: "text", name: "name", placeholder: "Name (optional)" });
  const sequence = el("input", { type: "text", name: "sequence", placeholder: "KITTI sequence, e.g. 0003",
    style: "width:190px" });
  const bar = el("div", { class: "progress", style: "flex:1;visibility:hidden" }, el("div", { style: "width:0" }));
  const status = el("span", { class: "muted", "data-testid": "upload-status" });
  const message = el("div");
  const submit = el("button", { type: "submit" }, "Upload");
  const form = el("form", { class: "inline", onsubmit: (event) => {
    event.preventDefault();
    if (!file.files.length) return;
    const body = new FormData();
    body.append("file", file.files[0]);
    if (name.value.trim()) body.append("name", name.value.trim());
    if (sequence.value.trim()) body.append("sequence", sequence.value.trim());
    // XMLHttpRequest: fetch() reports no upload progress.
    const xhr = new XMLHttpRequest();
    xhr.open("POST", "/v1/clips");
    for (const [k, v] of Object.entries(authHeaders())) xhr.setRequestHeader(k, v);
    xhr.upload.onprogress = (e) => {
      if (!e.lengthComputable) return;
      bar.firstChild.style.width = `${(100 * e.loaded) / e.total}%`;
      status.textContent = e.loaded < e.total ? `Uploading ${Math.round((100 * e.loaded) / e.total)}%` : "Processing…";
    };
    xhr.onload = () => {
      submit.disabled = false;
      let body = null;
      try { body = JSON.parse(xhr.responseText); } catch { body = xhr.responseText; }
      if (xhr.status >= 200 && xhr.status < 300) {
        status.textContent = `Uploaded clip ${body.id} (${body.num_frames} frames)`;
        message.replaceChildren();
        form.reset();
        onDone();
      } else {
        status.textContent = "Upload failed";
        showError(message, new ApiError(xhr.status, body));
      }
      bar.style.visibility = "hidden";
    };
    xhr.onerror = () => { submit.disabled = false; status.textContent = "Network error"; };
    submit.disabled = true;
    bar.style.visibility = "visible";
    status.textContent = "Uploading 0%";
    xhr.send(body);
  } }, file, name, sequence, submit, bar, status);
  return el("div", { class: "panel" }, el("h2", {}, "Upload a clip"),
    el("p", { class: "muted" }, "A video, a zip of images, or a zip of a KITTI tracking or MOTChallenge sequence."),
    form, message);
}

function clipTable(clips, onDeleted) {
  if (!clips.length) return el("div", { class: "empty" }, "No clips yet: upload one above.");
  return el("table", { class: "data", "data-testid": "clip-table" },
    el("thead", {}, el("tr", {}, ["ID", "Name", "Source", "Frames", "Size", "FPS", "Labels", "Poses", "Status",
      "Created", ""].map((h, i) => el("th", { class: i === 3 || i === 5 || i === 6 ? "num" : null }, h)))),
    el("tbody", {}, clips.map((c) => el("tr", { class: "link", "data-clip": c.id,
      onclick: () => { location.href = `/web/clip.html?id=${c.id}`; } },
    el("td", { class: "mono" }, c.id), el("td", {}, el("a", { href: `/web/clip.html?id=${c.id}` }, c.name)),
    el("td", {}, c.source_kind), el("td", { class: "num" }, c.num_frames), el("td", {}, `${c.width}×${c.height}`),
    el("td", { class: "num" }, fmt(c.fps, 1)), el("td", { class: "num" }, c.num_annotations ?? "—"),
    el("td", {}, c.has_poses ? "yes" : "—"), el("td", {}, badge(c.status)), el("td", { class: "muted" }, when(c.created_at)),
    el("td", {}, deleteButton(`Clip ${c.id}`, `/v1/clips/${c.id}`,
      `Delete clip ${c.id} (${c.name}) with its frames, annotations and pseudo labels? Its runs stay, without a clip.`,
      onDeleted))))));
}

shell("clips", async (main) => {
  const list = el("div", { class: "panel" }, el("h2", {}, "Clips"), el("div", { class: "empty" }, "Loading…"));
  const refresh = async () => {
    const clips = rows(await api("/v1/clips"));
    list.replaceChildren(el("div", { class: "controls", style: "padding-top:0" }, el("h2", { style: "margin:0" }, "Clips"),
      el("span", { style: "flex:1" }), clips.length ? clipJobLinks(clips.map((c) => c.id), true) : ""),
    clipTable(clips, refresh));
  };
  main.replaceChildren(el("h1", {}, "Clips"), uploadForm(() => refresh().catch((e) => showError(list, e))), list);
  await refresh();
});
