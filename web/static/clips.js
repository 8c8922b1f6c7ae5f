// Clips: the team's clips (found by name, a page at a time), an upload form (several files at once) with
// progress, deletion, and jobs on all the clips listed at once.
import { authHeaders, badge, clipJobLinks, deleteButton, el, fmt, listPage, pageOffset, pager, param, setQuery, shell,
  showError, when, ApiError, LIST_LIMIT } from "/web/app.js";

// One file's upload, its progress reported as it goes (XMLHttpRequest: fetch() reports no upload progress):
// the new clip, or an ApiError with the server's words.
function send(file, fields, onProgress) {
  const body = new FormData();
  body.append("file", file);
  for (const [k, v] of Object.entries(fields)) if (v) body.append(k, v);
  const xhr = new XMLHttpRequest();
  xhr.open("POST", "/v1/clips");
  for (const [k, v] of Object.entries(authHeaders())) xhr.setRequestHeader(k, v);
  xhr.upload.onprogress = (e) => { if (e.lengthComputable) onProgress(e.loaded / e.total); };
  return new Promise((resolve, reject) => {
    xhr.onload = () => {
      let reply = null;
      try { reply = JSON.parse(xhr.responseText); } catch { reply = xhr.responseText; }
      if (xhr.status >= 200 && xhr.status < 300) resolve(reply);
      else reject(new ApiError(xhr.status, reply));
    };
    xhr.onerror = () => reject(new Error("network error"));
    xhr.send(body);
  });
}

// Several files upload one after another; one that is refused is reported by name and the rest go on.
function uploadForm(onDone) {
  const file = el("input", { type: "file", name: "file", required: true, multiple: true, accept: ".mp4,.avi,.mkv,.mov,.zip",
    "data-testid": "upload-file" });
  const name = el("input", { type: "text", name: "name", placeholder: "Name (optional, one file)" });
  const sequence = el("input", { type: "text", name: "sequence", placeholder: "KITTI sequence, e.g. 0003",
    style: "width:190px" });
  const bar = el("div", { class: "progress", style: "flex:1;visibility:hidden" }, el("div", { style: "width:0" }));
  const status = el("span", { class: "muted", "data-testid": "upload-status" });
  const message = el("div");
  const submit = el("button", { type: "submit" }, "Upload");
  const form = el("form", { class: "inline writes", onsubmit: async (event) => {
    event.preventDefault();
    const files = [...file.files];
    if (!files.length) return;
    submit.disabled = true;
    bar.style.visibility = "visible";
    message.replaceChildren();
    const uploaded = [];
    const failed = [];
    for (const [i, f] of files.entries()) {
      const which = files.length > 1 ? ` ${i + 1}/${files.length} (${f.name})` : "";
      const fields = { name: files.length === 1 ? name.value.trim() : "", sequence: sequence.value.trim() };
      try {
        uploaded.push(await send(f, fields, (done) => {
          bar.firstChild.style.width = `${100 * done}%`;
          status.textContent = done < 1 ? `Uploading${which} ${Math.round(100 * done)}%` : `Processing${which}…`;
        }));
      } catch (error) {
        const named = error.message.includes(f.name) ? error.message : `${f.name}: ${error.message}`;
        failed.push(el("div", { class: "error", "data-testid": "error" }, named));
      }
      onDone();
    }
    status.textContent = uploaded.length === 1 && !failed.length
      ? `Uploaded clip ${uploaded[0].id} (${uploaded[0].num_frames} frames)`
      : `Uploaded ${uploaded.length} of ${files.length} clips${uploaded.length ? ` (${uploaded.map((c) => c.id).join(", ")})` : ""}`;
    message.replaceChildren(...failed);
    if (!failed.length) form.reset();
    submit.disabled = false;
    bar.style.visibility = "hidden";
  } }, file, name, sequence, submit, bar, status);
  return el("div", { class: "panel" }, el("h2", {}, "Upload clips"),
    el("p", { class: "muted" }, "Videos, zips of images, or zips of a KITTI tracking or MOTChallenge sequence; several at once upload one after another."),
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

// Clips found by name (`?q=`), a page at a time (`?offset=`).
shell("clips", async (main) => {
  const search = el("input", { type: "search", placeholder: "Find clips by name", "aria-label": "Find clips by name",
    value: param("q") ?? "" });
  const links = el("span");
  const list = el("div", {}, el("div", { class: "empty" }, "Loading…"));
  let offset = pageOffset();
  let asked = 0;  // a reply to an earlier search, come late, is dropped
  const refresh = async () => {
    const q = search.value.trim();
    const mine = ++asked;
    setQuery({ q, offset });
    const page = await listPage(`/v1/clips?${new URLSearchParams({ limit: LIST_LIMIT, offset, ...(q ? { q } : {}) })}`);
    if (mine !== asked) return;
    const clips = page.items;
    const whole = !q && clips.length === page.total;
    links.replaceChildren(clips.length ? clipJobLinks(clips.map((c) => c.id), whole ? "all" : "these") : "");
    list.replaceChildren(pager(page, "clips", LIST_LIMIT, offset, (to) => { offset = to; refresh().catch((e) => showError(list, e)); }),
      clips.length || !q ? clipTable(clips, refresh) : el("div", { class: "empty" }, `No clip's name holds “${q}”.`));
  };
  let typing = null;
  search.addEventListener("input", () => {
    clearTimeout(typing);
    typing = setTimeout(() => { offset = 0; refresh().catch((e) => showError(list, e)); }, 300);
  });
  main.replaceChildren(el("h1", {}, "Clips"), uploadForm(() => refresh().catch((e) => showError(list, e))),
    el("div", { class: "panel" }, el("div", { class: "controls", style: "padding-top:0" }, el("h2", { style: "margin:0" }, "Clips"),
      search, el("span", { style: "flex:1" }), links), list));
  await refresh();
});
