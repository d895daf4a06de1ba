// The users page (#/admin/users, admins only): every account with its state, disabled or enabled
// again and made to choose a new password by a button each; and a form to create a clinician
// (or an admin), by default made to choose their own password at first log-in.

import { call } from "./api.js";
import { field, h, select, showErrors } from "./dom.js";

export async function usersView(view, me) {
  const table = h("table", { id: "users-table" });
  const notice = h("p", { id: "users-notice", role: "status", "aria-live": "polite" });
  const form = h("form", { id: "user-form", novalidate: true }, h("h2", {}, "Create a user"),
    h("div", { class: "row" },
      field("user-username", "User name", h("input", { autocomplete: "off" }), { help: "3-64 letters, digits, . _ -" }),
      field("user-password", "First password", h("input", { type: "password", autocomplete: "new-password" }),
        { help: "At least 12 characters, not a common password; tell it to the user." }),
      field("user-role", "Role", select([["clinician", "clinician"], ["admin", "admin"]], "clinician"))),
    h("label", {}, h("input", { type: "checkbox", id: "user-must_change_password", checked: true }),
      " The user chooses a new password at first log-in"),
    h("div", { class: "error", id: "user-form-error", role: "alert" }),
    h("button", { type: "submit", id: "create-user" }, "Create user"));

  async function load() {
    const users = (await call("GET", "/api/v1/users?limit=500")).data?.items || [];
    table.replaceChildren(h("caption", {}, `${users.length} accounts`),
      h("thead", {}, h("tr", {}, ["User name", "Role", "State", "New password required", "Created", "Actions"].map((t) => h("th", { scope: "col" }, t)))),
      h("tbody", {}, users.map((u) => h("tr", { "data-username": u.username },
        h("td", {}, u.username), h("td", {}, u.role),
        h("td", { class: u.disabled ? "status-disabled state" : "state" }, u.disabled ? "disabled" : "active"),
        h("td", { class: "must-change" }, u.must_change_password ? "yes" : "no"),
        h("td", {}, u.created_at ? new Date(u.created_at).toLocaleString() : ""),
        h("td", { class: "admin-actions" }, u.id === me.id ? h("span", { class: "help" }, "you") : [
          h("button", { type: "button", class: "secondary toggle-disabled", "aria-label": `${u.disabled ? "Enable" : "Disable"} ${u.username}`,
            onclick: () => change(u, { disabled: !u.disabled }, u.disabled ? "enabled" : "disabled: every log-in of theirs ends now", "toggle-disabled") },
          u.disabled ? "Enable" : "Disable"),
          h("button", { type: "button", class: "secondary toggle-password", "aria-label": `${u.must_change_password ? "No longer require a new password of" : "Require a new password of"} ${u.username}`,
            onclick: () => change(u, { must_change_password: !u.must_change_password },
              u.must_change_password ? "no longer required to choose a new password" : "must choose a new password at their next log-in; their log-ins end now",
              "toggle-password") },
          u.must_change_password ? "Lift the password change" : "Require a new password")])))));
  }
  async function change(user, body, said, button) {
    const r = await call("PATCH", `/api/v1/users/${user.id}`, body);
    notice.textContent = r.status === 200 ? `${user.username}: ${said}.` : `${user.username} not changed: ${r.data?.detail}`;
    await load();
    // the table is drawn anew: the keyboard stays on the button just pressed
    table.querySelector(`tr[data-username="${CSS.escape(user.username)}"] .${button}`)?.focus();
  }
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const val = (k) => form.querySelector(`#user-${k}`);
    const body = { username: val("username").value, password: val("password").value, role: val("role").value,
      must_change_password: val("must_change_password").checked };
    const r = await call("POST", "/api/v1/users", body);
    if (r.status === 422) { showErrors(form, r.data.detail, "user"); return; }
    if (r.status !== 201) { form.querySelector("#user-form-error").textContent = r.data?.detail || "Could not create the user."; return; }
    form.reset();
    form.querySelectorAll(".error").forEach((x) => { x.textContent = ""; });
    notice.textContent = `${r.data.username} created (${r.data.role})${r.data.must_change_password ? "; they choose a new password at first log-in" : ""}.`;
    await load();
  });
  view.append(h("section", {}, h("h1", {}, "Users"), notice, table), h("section", {}, form));
  await load();
}
