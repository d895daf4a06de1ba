// Entry module of the web app (plain ES modules over the REST API, no build step):
// the hash router that picks a view for #/login, #/patients, #/patients/new, … and the start-up.

import { logout, token } from "./api.js";
import { loginView } from "./login.js";
import { patientFormView } from "./patient-form.js";
import { patientView } from "./patient.js";
import { patientsView } from "./patients.js";

const view = document.getElementById("view");

async function route() {
  document.getElementById("logout").hidden = !token();
  const hash = location.hash || "#/patients";
  if (!token() && hash !== "#/login") { location.hash = "#/login"; return; }
  view.replaceChildren();
  let m;
  if (hash === "#/login") return loginView(view);
  if (hash === "#/patients") return patientsView(view);
  if (hash === "#/patients/new") return patientFormView(view, null);
  if ((m = hash.match(/^#\/patients\/(\d+)\/edit$/))) return patientFormView(view, Number(m[1]));
  if ((m = hash.match(/^#\/patients\/(\d+)$/))) return patientView(view, Number(m[1]));
  location.hash = "#/patients";
}

document.getElementById("logout").addEventListener("click", logout);
window.addEventListener("hashchange", route);
route();
