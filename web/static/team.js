// Team: the team's API keys (one per machine or person, labelled; read-only ones for those who only browse),
// a new key shown once, and revocation.
import { api, deleteButton, el, setApiKey, shell, showError, when } from "/web/app.js";

function keyTable(keys, onChanged) {
  return el("table", { class: "data", "data-testid": "key-table" },
    el("thead", {}, el("tr", {}, ["Prefix", "Label", "Access", "Created", "Status", ""].map((h) => el("th", {}, h)))),
    el("tbody", {}, keys.map((k) => el("tr", { "data-key": k.id },
      el("td", { class: "mono" }, `p3d_${k.prefix}_…`), el("td", {}, k.label ?? "—"),
      el("td", {}, k.read_only ? "read-only" : "full"), el("td", { class: "muted" }, when(k.created_at)),
      el("td", {}, k.revoked_at ? `revoked ${when(k.revoked_at)}` : "active", k.current ? el("span", { class: "badge", style: "margin-left:8px" }, "this browser") : null),
      el("td", {}, k.revoked_at ? null : deleteButton(`Key ${k.prefix}`, `/v1/team/keys/${k.id}`,
        `Revoke key p3d_${k.prefix}_… (${k.label ?? "no label"})? It stops working at once.`
          + (k.current ? " This browser uses it and will need another key." : ""),
        () => { if (k.current) { setApiKey(""); location.reload(); } else onChanged(); }, "Revoke"))))));
}

function newKeyForm(onCreated) {
  const label = el("input", { type: "text", placeholder: "Label, e.g. laptop (optional)", maxlength: 100, "aria-label": "Key label",
    style: "width:260px" });
  const readOnly = el("input", { type: "checkbox", "aria-label": "Read-only" });
  const shown = el("div");
  const form = el("form", { class: "inline", onsubmit: async (event) => {
    event.preventDefault();
    let created;
    try {
      created = await api("/v1/team/keys", { method: "POST",
        body: { ...(label.value.trim() ? { label: label.value.trim() } : {}), read_only: readOnly.checked } });
    } catch (error) { showError(shown, error); return; }
    form.reset();
    shown.replaceChildren(el("div", { class: "notice", style: "margin-top:10px", "data-testid": "new-key" },
      "Copy this key now: it is shown only this once. ", el("code", { class: "mono" }, created.key), " ",
      el("button", { type: "button", class: "secondary", onclick: () => { setApiKey(created.key); location.reload(); } },
        "Use in this browser")));
    onCreated();
  } }, label, el("label", { title: "Browses the team's clips, runs and models and opens the 3D viewer; changes nothing" },
    readOnly, " read-only"), el("button", { type: "submit" }, "Create key"));
  return el("div", { class: "panel writes" }, el("h2", {}, "New key"),
    el("p", { class: "muted" }, "One key per machine or person, so that one can be revoked without the others; "
      + "a read-only key for those who only browse the tracks."), form, shown);
}

shell("team", async (main) => {
  const team = await api("/v1/team");
  const list = el("div", { class: "panel" });
  const refresh = async () => list.replaceChildren(el("h2", {}, "API keys"), keyTable(await api("/v1/team/keys"), refresh));
  main.replaceChildren(el("h1", {}, `Team ${team.name}`), list, newKeyForm(refresh));
  await refresh();
  document.title = `Team ${team.name} · P3DTrack`;
});
