// The plan's 3D viewer: a button that asks the API for a viewer of the plan and embeds it.

import { call } from "./api.js";
import { h } from "./dom.js";

export function viewerButton(id, jobId, box) {
  const button = h("button", { type: "button", id: "open-viewer" }, "Show in 3D");
  button.addEventListener("click", async () => {
    const r = await call("POST", `/api/v1/patients/${id}/plans/${jobId}/viewer`);
    if (r.status === 201) box.replaceChildren(h("iframe", { class: "viewer", src: r.data.url, title: "3D viewer of the plan" }),
      h("a", { href: r.data.url, target: "_blank", rel: "noopener" }, "open the viewer in its own tab"));
  });
  return button;
}
