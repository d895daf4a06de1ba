// The plan step of the patient page: its result (the latest plan on opening) and, folded away
// once there is one, the options for the candidate grafts and a planning job started and followed.

import { call } from "./api.js";
import { field, h, select } from "./dom.js";
import { jobPanel } from "./jobs.js";
import { showPlan } from "./plan-result.js";

export function planSection(id) {
  const section = h("section", { id: "plan" }, h("h2", {}, "Surgical plan"),
    h("p", { class: "help" }, "Simulates each candidate graft on the calibrated knee and ranks them by how closely they restore the intact twin's ligament strains (Table 3.4)."));
  const single = h("input", { type: "checkbox", checked: true }), double = h("input", { type: "checkbox", checked: true });
  const augmentation = h("input", { type: "checkbox", id: "plan-am-augmentation" });
  const tensions = h("input", { value: "20, 40, 60, 90" });
  const samples = h("input", { type: "number", min: "0", max: "64", step: "1", value: "0" });
  const graft = select([["bptb", "bone–patellar tendon–bone"], ["hamstring", "quadrupled hamstring"], ["quadriceps", "quadriceps tendon"]], "bptb");
  const { panel, follow } = jobPanel("plan");
  const result = h("div", { id: "plan-result" });
  const error = h("div", { class: "error", id: "plan-form-error", role: "alert" });
  const button = h("button", { type: "button", id: "start-plan" }, "Plan");
  button.addEventListener("click", async () => {
    error.textContent = "";
    const bundles = [single.checked ? "single" : null, double.checked ? "double" : null,
      augmentation.checked ? "am_augmentation" : null].filter(Boolean);
    const options = { bundles, grafts: [graft.value],
      tensions: tensions.value.split(/[,; ]+/).filter(Boolean).map((t) => ({ pretension_n: Number(t) })) };
    const n = Number(samples.value);
    const r = await call("POST", `/api/v1/patients/${id}/plans`, n > 0 ? { options, uncertainty: n } : { options });
    if (r.status !== 202) { error.textContent = (r.data?.detail || []).map?.((d) => `${(d.loc || []).slice(1).join(".")}: ${d.msg}`).join("; ") || r.data?.detail || "Could not start."; return; }
    await follow(r.data.status_url, async (job) => showPlan(result, id, (await call("GET", job.result_url)).data, job.id));
  });
  const options = h("details", { id: "plan-options", class: "screen-only", open: true }, h("summary", {}, "Plan options"), h("div", { class: "row" },
    h("fieldset", {}, h("legend", {}, "Graft bundles"), h("label", {}, single, " single (anteromedial)"), h("label", {}, double, " double"),
      h("label", {}, augmentation, " anteromedial augmentation (native posterolateral bundle kept)")),
    field("plan-tensions", "Pretensions at 30°", tensions, { unit: "N", help: "Comma-separated; the default is the dissertation's 20, 40, 60, 90 N." }),
    field("plan-graft", "Graft", graft),
    field("plan-uncertainty", "Knees drawn from the calibration's uncertainty", samples,
      { help: "0: plan the calibrated knee only; 2-64: also each candidate's chance of being best (each sample costs one plan)." })), h("p", { class: "help" }, "Tibial tunnel: the native footprint and an octagon of 10 mm apothem around it."),
    button, error, panel);
  section.append(result, options);
  (async () => {
    const list = (await call("GET", `/api/v1/patients/${id}/plans`)).data?.items || [];
    const last = list.find((j) => j.status === "succeeded");
    if (last) {
      options.open = false; // the result leads; planning again is a click away
      showPlan(result, id, (await call("GET", last.result_url)).data, last.job_id);
    }
  })();
  return section;
}
