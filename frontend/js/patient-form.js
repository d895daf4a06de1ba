// The patient form (#/patients/new, #/patients/{id}/edit): the patient's data and MRI ligament
// lengths, saved in two requests, with the API's validation messages under each field.

import { call } from "./api.js";
import { field, h, num, select, showErrors } from "./dom.js";

const MRI_LIGAMENTS = ["acl", "pcl", "mcl", "lcl"];

export async function patientFormView(view, id) {
  const existing = id ? (await call("GET", `/api/v1/patients/${id}`)).data : null;
  const mri = id ? (await call("GET", `/api/v1/patients/${id}/mri`)).data : {};
  const v = (k, d = "") => (existing ? existing[k] : d);
  const form = h("form", { id: "patient-form", novalidate: true },
    h("h1", {}, id ? `Edit patient ${existing.code}` : "New patient"),
    field("patient-code", "Pseudonymous code", h("input", { value: v("code") }), { help: "No names: letters, digits, . _ - only." }),
    h("div", { class: "row" },
      field("patient-birth_year", "Birth year", num({ value: v("birth_year"), step: 1 })),
      field("patient-sex", "Sex", select([["female", "female"], ["male", "male"], ["other", "other"]], v("sex", "female"))),
      field("patient-injured_side", "Injured side", select([["right", "right"], ["left", "left"]], v("injured_side", "right")))),
    h("div", { class: "row" },
      field("patient-height_m", "Height", num({ value: v("height_m") }), { unit: "m" }),
      field("patient-mass_kg", "Mass", num({ value: v("mass_kg") }), { unit: "kg" })),
    h("h2", {}, "MRI ligament lengths (optional)"),
    h("div", { class: "row" }, MRI_LIGAMENTS.map((l) =>
      field(`mri-${l}_length_mm`, `${l.toUpperCase()} length`, num({ value: mri?.[`${l}_length_mm`] ?? "" }), { unit: "mm" }))),
    h("div", { class: "error", id: "patient-form-error", role: "alert" }),
    h("button", { type: "submit" }, "Save"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const val = (k) => form.querySelector(`#patient-${k}`).value;
    const body = { code: val("code"), birth_year: val("birth_year") === "" ? null : Number(val("birth_year")),
      sex: val("sex"), height_m: val("height_m") === "" ? null : Number(val("height_m")),
      mass_kg: val("mass_kg") === "" ? null : Number(val("mass_kg")), injured_side: val("injured_side") };
    const r = await call(id ? "PUT" : "POST", id ? `/api/v1/patients/${id}` : "/api/v1/patients", body);
    if (r.status === 422) { showErrors(form, r.data.detail, "patient"); return; }
    if (r.status !== 200 && r.status !== 201) { form.querySelector("#patient-form-error").textContent = r.data?.detail || "Could not save."; return; }
    const lengths = {};
    for (const l of MRI_LIGAMENTS) {
      const x = form.querySelector(`#mri-${l}_length_mm`).value;
      if (x !== "") lengths[`${l}_length_mm`] = Number(x);
    }
    const m = await call("PUT", `/api/v1/patients/${r.data.id}/mri`, lengths);
    if (m.status === 422) { showErrors(form, m.data.detail, "mri"); return; }
    location.hash = `#/patients/${r.data.id}`;
  });
  view.append(h("section", {}, form));
}
