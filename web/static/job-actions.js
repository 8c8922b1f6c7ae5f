// What the job list and the job page share: which states are final, and the cancel button.
import { api, el } from "/web/app.js";

export const FINAL = new Set(["succeeded", "failed", "cancelled"]);

// Nothing for a finished job: there is nothing left to cancel.
export function cancelButton(job, onDone) {
  if (FINAL.has(job.state)) return null;
  return el("button", { class: "danger writes", "data-testid": `cancel-${job.id}`,
    onclick: async (event) => {
      event.stopPropagation();
      if (!confirm(`Cancel job ${job.id} (${job.kind})?`)) return;
      await api(`/v1/jobs/${job.id}`, { method: "DELETE" });
      onDone();
    } }, "Cancel");
}
