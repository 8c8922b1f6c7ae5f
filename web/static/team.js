// Team: the team's API keys (one per machine or person, labelled; read-only ones for those who only browse),
// a new key shown once, and revocation; its webhooks, each with its last delivery.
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

// A form of `fields` that POSTs `body()` to `path` and shows `reveal(created)` beneath it: what is shown only
// this once (a key, a webhook's secret), or the refusal.
function createForm(path, body, reveal, onCreated, ...fields) {
  const shown = el("div");
  const form = el("form", { class: "inline", onsubmit: async (event) => {
    event.preventDefault();
    let created;
    try { created = await api(path, { method: "POST", body: body() }); } catch (error) { showError(shown, error); return; }
    form.reset();
    shown.replaceChildren(el("div", { class: "notice", style: "margin-top:10px" }, reveal(created)));
    onCreated();
  } }, ...fields);
  return [form, shown];
}

function newKeyForm(onCreated) {
  const label = el("input", { type: "text", placeholder: "Label, e.g. laptop (optional)", maxlength: 100, "aria-label": "Key label",
    style: "width:260px" });
  const readOnly = el("input", { type: "checkbox", "aria-label": "Read-only" });
  const form = createForm("/v1/team/keys",
    () => ({ ...(label.value.trim() ? { label: label.value.trim() } : {}), read_only: readOnly.checked }),
    (created) => el("span", { "data-testid": "new-key" }, "Copy this key now: it is shown only this once. ",
      el("code", { class: "mono" }, created.key), " ",
      el("button", { type: "button", class: "secondary", onclick: () => { setApiKey(created.key); location.reload(); } },
        "Use in this browser")),
    onCreated, label, el("label", { title: "Browses the team's clips, runs and models and opens the 3D viewer; changes nothing" },
      readOnly, " read-only"), el("button", { type: "submit" }, "Create key"));
  return el("div", { class: "panel writes" }, el("h2", {}, "New key"),
    el("p", { class: "muted" }, "One key per machine or person, so that one can be revoked without the others; "
      + "a read-only key for those who only browse the tracks."), form);
}

const EVENTS = ["job.succeeded", "job.failed", "job.cancelled"];

// The last delivery of a webhook: when, which event, and what the endpoint answered (or why nothing came).
function lastDelivery(h) {
  if (!h.last_at) return el("span", { class: "muted" }, "none yet");
  const ok = h.last_error == null;
  return el("span", { class: ok ? "" : "error-text", title: h.last_error ?? "" },
    `${h.last_event} · ${ok ? h.last_status : h.last_error} · ${when(h.last_at)}`);
}

function webhookTable(hooks, onChanged) {
  if (!hooks.length) return el("div", { class: "empty" }, "No webhooks: add one to hear when the team's jobs end.");
  return el("table", { class: "data", "data-testid": "webhook-table" },
    el("thead", {}, el("tr", {}, ["URL", "Events", "Last delivery", ""].map((h) => el("th", {}, h)))),
    el("tbody", {}, hooks.map((h) => el("tr", { "data-webhook": h.id },
      el("td", { class: "mono" }, h.url), el("td", {}, h.events.join(", ")), el("td", { "data-testid": "last-delivery" }, lastDelivery(h)),
      el("td", {}, el("div", { class: "controls" },
        el("button", { class: "secondary writes", onclick: async () => {
          try { await api(`/v1/team/webhooks/${h.id}/test`, { method: "POST" }); } catch (error) { alert(error.message); }
          onChanged();
        } }, "Send test"),
        deleteButton(`Webhook ${h.id}`, `/v1/team/webhooks/${h.id}`, `Delete the webhook to ${h.url}?`, onChanged)))))));
}

// A new webhook: its URL and the job endings it hears; its secret, which signs each body, is shown once.
function newWebhookForm(onCreated) {
  const url = el("input", { type: "url", required: true, placeholder: "https://example.org/p3dtrack", "aria-label": "Webhook URL",
    style: "width:320px" });
  const boxes = EVENTS.map((e) => el("input", { type: "checkbox", checked: true, value: e, "aria-label": e }));
  const form = createForm("/v1/team/webhooks",
    () => ({ url: url.value.trim(), events: boxes.filter((b) => b.checked).map((b) => b.value) }),
    (created) => el("span", { "data-testid": "new-webhook" }, "Its signing secret, shown only this once: ",
      el("code", { class: "mono" }, created.secret), ". Each body comes with X-P3DTrack-Signature: sha256=HMAC-SHA256(secret, body)."),
    onCreated, url, boxes.map((b) => el("label", {}, b, ` ${b.value.slice(4)}`)), el("button", { type: "submit" }, "Add webhook"));
  return el("div", { class: "writes", style: "margin-top:12px" }, form);
}

shell("team", async (main, team) => {
  const list = el("div", { class: "panel" });
  const refresh = async () => list.replaceChildren(el("h2", {}, "API keys"), keyTable(await api("/v1/team/keys"), refresh));
  const hooks = el("div");
  const refreshHooks = async () => hooks.replaceChildren(webhookTable(await api("/v1/team/webhooks"), refreshHooks));
  main.replaceChildren(el("h1", {}, `Team ${team.name}`), list, newKeyForm(refresh),
    el("div", { class: "panel" }, el("h2", {}, "Webhooks"),
      el("p", { class: "muted" }, "The service POSTs a job to each URL when it ends (the events it asks for), signed with its secret."),
      hooks, newWebhookForm(refreshHooks)));
  await Promise.all([refresh(), refreshHooks()]);
  document.title = `Team ${team.name} · P3DTrack`;
});
