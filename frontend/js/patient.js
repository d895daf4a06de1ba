// One patient's page (#/patients/{id}/{step}) in four steps: examination, calibration, plan and
// report, one shown at a time (all of them when printed), each loading its own data. Without a
// step in the address it opens where the work stands: the plan once there is one, else the
// calibration once fitted, else the examination.

import { call } from "./api.js";
import { calibrationSection } from "./calibration.js";
import { h } from "./dom.js";
import { examSection } from "./exam.js";
import { planSection } from "./plan.js";
import { reportSection } from "./report.js";

export const STEPS = [["exam", "Examination"], ["calibration", "Calibration"], ["plan", "Plan"], ["report", "Report"]];

async function furthestStep(id) {
  const finished = async (what) => ((await call("GET", `/api/v1/patients/${id}/${what}?limit=50`)).data?.items || [])
    .some((j) => j.status === "succeeded");
  if (await finished("plans")) return "plan";
  if (await finished("calibrations")) return "calibration";
  return "exam";
}

export async function patientView(view, id, step) {
  const patient = (await call("GET", `/api/v1/patients/${id}`)).data;
  if (!patient) { view.append(h("section", {}, "No such patient.")); return null; }
  const parts = { exam: examSection(id), calibration: calibrationSection(id), plan: planSection(id), report: reportSection(id) };
  const links = Object.fromEntries(STEPS.map(([key, label], i) =>
    [key, h("a", { href: `#/patients/${id}/${key}`, id: `step-${key}` }, `${i + 1}. ${label}`)]));
  const steps = STEPS.map(([key, label], i) => {
    const next = STEPS[i + 1];
    return h("div", { class: "step", id: `step-${key}-panel`, "data-step": key, role: "region", "aria-label": label },
      parts[key], next ? h("p", { class: "next-step" }, h("a", { href: `#/patients/${id}/${next[0]}` }, `Next: ${next[1]} →`)) : "");
  });
  view.append(h("section", {}, h("h1", {}, `Patient ${patient.code}`),
    h("p", {}, `${patient.sex}, born ${patient.birth_year}, ${patient.height_m} m, ${patient.mass_kg} kg, injured side ${patient.injured_side} · `,
      h("a", { href: `#/patients/${id}/edit`, class: "screen-only" }, "edit")),
    h("nav", { class: "steps", "aria-label": "Steps" }, h("ol", {}, STEPS.map(([key]) => h("li", {}, links[key]))))), ...steps);

  function show(wanted) {
    for (const panel of steps) {
      const here = panel.dataset.step === wanted;
      panel.hidden = !here;
      if (here) links[panel.dataset.step].setAttribute("aria-current", "step");
      else links[panel.dataset.step].removeAttribute("aria-current");
      // a plot drawn while its step was hidden has no width: fit it now it shows
      if (here) panel.querySelectorAll(".js-plotly-plot").forEach((plot) => Plotly.Plots.resize(plot));
    }
  }
  show(step || await furthestStep(id));
  return { show };
}
