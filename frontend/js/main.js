// Entry module of the web app (plain ES modules over the REST API, no build step): the hash
// router that picks a view for #/login, #/patients, #/patients/{id}/{step}, #/admin/..., the
// header's navigation (the admin pages for admins only) and the start-up.

import { call, logout, token } from "./api.js";
import { auditView } from "./admin-audit.js";
import { usersView } from "./admin-users.js";
import { h } from "./dom.js";
import { loginView } from "./login.js";
import { patientFormView } from "./patient-form.js";
import { patientView, STEPS } from "./patient.js";
import { patientsView } from "./patients.js";

const view = document.getElementById("view");
const nav = document.getElementById("nav");
let me = null, mounted = null; // the logged-in user; the patient page on screen, whose step may change in place

async function whoAmI() {
  if (!me || me.token !== token()) me = { token: token(), ...(await call("GET", "/api/v1/users/me")).data };
  return me;
}

function drawNav(user, hash) {
  const links = [["#/patients", "Patients"], ...(user.role === "admin" ? [["#/admin/users", "Users"], ["#/admin/audit", "Audit log"]] : [])];
  nav.replaceChildren(...links.map(([href, label]) => h("a", { href, "aria-current": hash.startsWith(href) ? "page" : null }, label)));
  nav.hidden = false;
}

async function route() {
  document.getElementById("logout").hidden = !token();
  const hash = location.hash || "#/patients";
  if (!token() && hash !== "#/login") { location.hash = "#/login"; return; }
  let m;
  const patient = hash.match(/^#\/patients\/(\d+)(?:\/(\w+))?$/);
  const step = patient && STEPS.some(([key]) => key === patient[2]) ? patient[2] : null;
  if (patient && mounted && mounted.id === Number(patient[1]) && step) { mounted.page.show(step); return; }
  mounted = null;
  view.replaceChildren();
  nav.hidden = true;
  if (hash === "#/login") { me = null; return loginView(view); }
  const user = await whoAmI();
  drawNav(user, hash);
  if (hash === "#/patients") return patientsView(view);
  if (hash === "#/patients/new") return patientFormView(view, null);
  if ((m = hash.match(/^#\/patients\/(\d+)\/edit$/))) return patientFormView(view, Number(m[1]));
  if (patient) {
    const page = await patientView(view, Number(patient[1]), step);
    if (page) mounted = { id: Number(patient[1]), page };
    return;
  }
  if (hash.startsWith("#/admin/")) {
    if (user.role !== "admin") { view.append(h("section", {}, h("h1", {}, "Admins only"), h("p", {}, "Only an administrator may see this page."))); return; }
    if (hash === "#/admin/users") return usersView(view, user);
    if (hash === "#/admin/audit") return auditView(view);
  }
  location.hash = "#/patients";
}

document.getElementById("logout").addEventListener("click", logout);
window.addEventListener("hashchange", route);
route();
