// One patient's page (#/patients/{id}): the patient's summary, then the examination, calibration
// and plan sections, each of which loads its own data.

import { call } from "./api.js";
import { calibrationSection } from "./calibration.js";
import { h } from "./dom.js";
import { examSection } from "./exam.js";
import { planSection } from "./plan.js";

export async function patientView(view, id) {
  const patient = (await call("GET", `/api/v1/patients/${id}`)).data;
  if (!patient) { view.append(h("section", {}, "No such patient.")); return; }
  view.append(h("section", {}, h("h1", {}, `Patient ${patient.code}`),
    h("p", {}, `${patient.sex}, born ${patient.birth_year}, ${patient.height_m} m, ${patient.mass_kg} kg, injured side ${patient.injured_side} · `,
      h("a", { href: `#/patients/${id}/edit` }, "edit"))));
  view.append(examSection(id), calibrationSection(id), planSection(id));
}
