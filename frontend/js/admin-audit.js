// The audit log page (#/admin/audit, admins only): who did what to which object and when,
// filtered by user, patient, action, outcome and time, newest first a page at a time, and the
// same filtered rows exported as a CSV file.

import { call, token } from "./api.js";
import { field, h, num, select, showErrors } from "./dom.js";

const PAGE = 50;
const ANY = [["", "any"]];

export async function auditView(view) {
  const users = (await call("GET", "/api/v1/users?limit=500")).data?.items || [];
  const form = h("form", { id: "audit-form", novalidate: true },
    h("div", { class: "row" },
      field("audit-user_id", "User", select([...ANY, ...users.map((u) => [String(u.id), u.username])], "")),
      field("audit-patient_id", "Patient id", num({ min: 1, step: 1 })),
      field("audit-action", "Action", select([...ANY, ["read", "read"], ["create", "create"], ["update", "update"], ["delete", "delete"]], "")),
      field("audit-outcome", "Outcome", select([...ANY, ["ok", "done"], ["failed", "failed (wrong password)"], ["throttled", "throttled"], ["denied", "denied"]], ""))),
    h("div", { class: "row" },
      field("audit-since", "From", h("input", { type: "datetime-local", step: 1 }), { help: "your local time" }),
      field("audit-until", "To", h("input", { type: "datetime-local", step: 1 }), { help: "your local time" })),
    h("div", { class: "error", id: "audit-form-error", role: "alert" }),
    h("div", { class: "row" }, h("div", {}, h("button", { type: "submit", id: "audit-filter" }, "Show entries")),
      h("div", {}, h("button", { type: "button", class: "secondary", id: "audit-export" }, "Export as CSV"))));
  const summary = h("p", { id: "audit-summary", role: "status", "aria-live": "polite" });
  const table = h("table", { id: "audit-table" });
  const newer = h("button", { type: "button", class: "secondary", id: "audit-newer" }, "Newer entries");
  const older = h("button", { type: "button", class: "secondary", id: "audit-older" }, "Older entries");
  let offset = 0;

  function filters() {
    // the form's filters as the API's query; a local date-time sent as UTC with its offset
    const params = new URLSearchParams();
    for (const key of ["user_id", "patient_id", "action", "outcome"]) {
      const value = form.querySelector(`#audit-${key}`).value;
      if (value !== "") params.set(key, value);
    }
    for (const key of ["since", "until"]) {
      const value = form.querySelector(`#audit-${key}`).value;
      if (value !== "") params.set(key, new Date(value).toISOString());
    }
    return params;
  }
  async function load() {
    const params = filters();
    params.set("offset", offset); params.set("limit", PAGE);
    const r = await call("GET", `/api/v1/audit?${params}`);
    if (r.status === 422) { showErrors(form, r.data.detail, "audit"); return; }
    form.querySelectorAll(".error").forEach((x) => { x.textContent = ""; });
    const page = r.data;
    summary.textContent = page.total ? `Entries ${offset + 1}–${offset + page.items.length} of ${page.total}, newest first.` : "No entries match.";
    table.replaceChildren(h("thead", {}, h("tr", {}, ["When", "User", "Action", "Object", "Patient", "Outcome", "Address"].map((t) => h("th", { scope: "col" }, t)))),
      h("tbody", {}, page.items.map((e) => h("tr", { "data-id": e.id, "data-action": e.action, "data-user": e.username ?? "" },
        h("td", {}, new Date(e.at).toLocaleString()), h("td", {}, e.username ?? (e.typed_username ? `“${e.typed_username}” (no account)` : "—")),
        h("td", {}, e.action), h("td", {}, e.resource_id ? `${e.resource} ${e.resource_id}` : e.resource),
        h("td", {}, e.patient_id ?? ""), h("td", {}, e.outcome), h("td", {}, e.address ?? "")))));
    newer.disabled = offset === 0;
    older.disabled = offset + page.items.length >= page.total;
  }
  form.addEventListener("submit", (e) => { e.preventDefault(); offset = 0; load(); });
  newer.addEventListener("click", () => { offset = Math.max(0, offset - PAGE); load(); });
  older.addEventListener("click", () => { offset += PAGE; load(); });
  form.querySelector("#audit-export").addEventListener("click", async () => {
    const response = await fetch(`/api/v1/audit.csv?${filters()}`, { headers: { Authorization: `Bearer ${token()}` } });
    if (response.status === 422) { showErrors(form, (await response.json()).detail, "audit"); return; }
    if (!response.ok) { form.querySelector("#audit-form-error").textContent = "The export failed."; return; }
    const link = h("a", { href: URL.createObjectURL(await response.blob()), download: "acldss-audit.csv" });
    document.body.append(link); link.click(); link.remove();
  });
  view.append(h("section", {}, h("h1", {}, "Audit log"),
    h("p", { class: "help" }, "Every access to patient data and accounts, and every refusal. Reading this log is itself recorded."), form),
    h("section", {}, summary, table, h("div", { class: "row" }, h("div", {}, newer), h("div", {}, older))));
  await load();
}
