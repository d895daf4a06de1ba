// The progress panel that calibration and planning share: a bar, the job's status with its
// queue position, a cancel button, and a poll of the job until it ends.

import { call } from "./api.js";
import { h } from "./dom.js";

export function jobPanel(prefix) {
  const bar = h("div", {});
  const text = h("div", { id: `${prefix}-status`, "aria-live": "polite" });
  const cancel = h("button", { type: "button", class: "secondary", id: `${prefix}-cancel`, hidden: true }, "Cancel");
  const panel = h("div", { id: `${prefix}-progress`, class: "screen-only" }, h("div", { class: "progress", role: "progressbar", "aria-label": `${prefix} progress` }, bar), text, cancel);
  async function follow(statusUrl, done) {
    cancel.hidden = false;
    cancel.onclick = () => call("POST", `${statusUrl}/cancel`);
    for (;;) {
      const job = (await call("GET", statusUrl)).data;
      bar.style.width = `${Math.round(job.progress * 100)}%`;
      text.textContent = `${job.status}` + (job.queue_position ? ` — position ${job.queue_position} in the queue` : "") + (job.message ? ` — ${job.message}` : "") +
        (job.error ? ` — ${job.error}` : "");
      if (["succeeded", "failed", "cancelled"].includes(job.status)) { cancel.hidden = true; if (job.status === "succeeded") await done(job); return job; }
      await new Promise((r) => setTimeout(r, 500));
    }
  }
  return { panel, follow };
}
