// The patients list (#/patients): a table of patients, searched by pseudonymous code as one types.

import { call } from "./api.js";
import { field, h } from "./dom.js";

export async function patientsView(view) {
  const search = h("input", { id: "patient-search", type: "search", placeholder: "code contains…" });
  const table = h("table", { id: "patient-table" });
  async function load() {
    const r = await call("GET", `/api/v1/patients?limit=200&code=${encodeURIComponent(search.value)}`);
    table.replaceChildren(h("thead", {}, h("tr", {}, ["Code", "Birth year", "Sex", "Height m", "Mass kg", "Injured side"].map((t) => h("th", {}, t)))),
      h("tbody", {}, (r.data?.items || []).map((p) => h("tr", {},
        h("td", {}, h("a", { href: `#/patients/${p.id}` }, p.code)), h("td", {}, p.birth_year), h("td", {}, p.sex),
        h("td", {}, p.height_m), h("td", {}, p.mass_kg), h("td", {}, p.injured_side)))));
  }
  search.addEventListener("input", load);
  view.append(h("section", {}, h("h1", {}, "Patients"),
    h("div", { class: "row" }, field("patient-search", "Search by pseudonymous code", search),
      h("div", {}, h("a", { href: "#/patients/new" }, h("button", { type: "button", id: "new-patient" }, "New patient")))),
    table));
  await load();
}
