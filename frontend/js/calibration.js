// The calibration section of the patient page: starts a fit of the knee model to the
// examination's tests, follows the job, and shows the fit of each test and the parameters
// with their posterior spread (the latest fit on opening).

import { call } from "./api.js";
import { field, h, num } from "./dom.js";
import { EXAM_KINDS } from "./constants.js";
import { jobPanel } from "./jobs.js";
import { draw } from "./plots.js";

export function calibrationSection(id) {
  const section = h("section", { id: "calibration" }, h("h2", {}, "Calibration"),
    h("p", { class: "help" }, "Fits the knee model's ligaments to every saved test of both knees at once (dissertation eq. 3.7, each reading weighted by its device's noise); the healthy knee's tests, if given, fit the intact twin's ACL."));
  const starts = num({ value: 8, step: 1, min: 1, max: 64 });
  const { panel, follow } = jobPanel("calibration");
  const result = h("div", { id: "calibration-result" });
  const button = h("button", { type: "button", id: "calibrate" }, "Calibrate");
  const error = h("div", { class: "error", id: "calibration-form-error", role: "alert" });
  button.addEventListener("click", async () => {
    error.textContent = "";
    const r = await call("POST", `/api/v1/patients/${id}/calibrations`, { starts: Number(starts.value) });
    if (r.status !== 202) { error.textContent = (r.data?.detail?.[0]?.msg) || r.data?.detail || "Could not start."; return; }
    await follow(r.data.status_url, async (job) => showCalibration((await call("GET", job.result_url)).data));
  });
  function showCalibration(c) {
    const plot = h("div", { class: "plot", id: "fit-plot" });
    const flagged = new Set(c.unidentifiable);
    const flag = (key) => (flagged.has(key) ? h("span", { class: "flag", title: "the test cannot identify it" }, " *") : "");
    const sd = (key, digits) => {
      const p = c.posterior?.parameters?.[key];
      return p ? h("span", { class: "sd" }, ` ± ${p.sd.toFixed(digits)}`) : "";
    };
    const bundles = { ...c.parameters, ...(c.intact_twin?.parameters || {}) };
    const rows = Object.entries(bundles).map(([name, p]) => h("tr", {}, h("td", {}, name),
      h("td", {}, p.stiffness_n.toFixed(0), sd(`${name}.stiffness_n`, 0), flag(`${name}.stiffness_n`)),
      h("td", {}, p.reference_strain.toFixed(3), sd(`${name}.reference_strain`, 3), flag(`${name}.reference_strain`))));
    if (c.meniscus) {  // the meniscal horns' one fitted modulus, a parameter like the bundles'
      const key = "meniscus.youngs_modulus_mpa";
      rows.push(h("tr", { id: "meniscus-row" }, h("td", {}, "meniscal horns"),
        h("td", {}, `${c.meniscus.youngs_modulus_mpa.toFixed(1)} MPa (Young's modulus)`, sd(key, 1), flag(key)), h("td", {}, "—")));
    }
    const table = h("table", { id: "parameter-table" }, h("thead", {}, h("tr", {}, ["Bundle", "Stiffness (N per unit strain)", "Reference strain"].map((t) => h("th", {}, t)))),
      h("tbody", {}, rows));
    const unit = (u) => (u === "deg" ? "°" : " mm");
    const tests = h("table", { id: "test-fit-table" }, h("thead", {}, h("tr", {}, ["Test", "Knee", "Flexion", "Fit RMS", "Assumed noise"].map((t) => h("th", {}, t)))),
      h("tbody", {}, (c.tests || []).map((t) => h("tr", { "data-kind": t.kind, "data-knee": t.knee }, h("td", {}, EXAM_KINDS[t.kind]?.label || t.kind), h("td", {}, t.knee),
        h("td", {}, `${t.flexion_deg}°`), h("td", { class: "rms" }, `${t.rms.toFixed(2)}${unit(t.unit)}`), h("td", {}, `${t.noise}${unit(t.unit)}`)))));
    const rotation = c.rms_deg === null || c.rms_deg === undefined ? "" : `, ${c.rms_deg.toFixed(2)}° over the rotation tests`;
    const total = c.identifiable.length + c.unidentifiable.length;
    result.replaceChildren(h("p", { id: "calibration-rms" }, `Fit RMS ${c.rms_mm.toFixed(2)} mm over the translation tests${rotation}; ${c.starts} starts, ${c.near_optimal} near-optimal; ${c.identifiable.length} of ${total} parameters identifiable.`),
      plot, tests, table, h("p", { class: "help" }, "± one posterior standard deviation. * not identifiable from these tests: read nothing into these values; add the tests that load them (the healthy knee's, varus-valgus)."));
    draw(plot, [
      { x: c.points.map((p) => p.measured_mm), y: c.points.map((p) => p.force_n), mode: "markers", name: "measured" },
      { x: c.points.map((p) => p.fitted_mm), y: c.points.map((p) => p.force_n), mode: "lines+markers", name: "fitted" }],
      { x: "anterior tibial translation (mm)", y: "anterior force (N)", title: "Lachman: measured and fitted" });
  }
  section.append(h("div", { class: "row screen-only" }, field("calibration-starts", "Optimiser starts", starts, { help: "More starts: a surer optimum, a longer wait." }),
    h("div", {}, button)), error, panel, result);
  (async () => {
    const list = (await call("GET", `/api/v1/patients/${id}/calibrations`)).data?.items || [];
    const last = list.find((j) => j.status === "succeeded");
    if (last) showCalibration((await call("GET", last.result_url)).data);
  })();
  return section;
}
