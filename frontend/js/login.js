// The log-in view (#/login): user name and password for a token, kept for the session. A user
// whose password an admin requires changed is asked for a new one, which logs them in.

import { call, setToken } from "./api.js";
import { field, h, showErrors } from "./dom.js";

export function loginView(view) {
  const form = h("form", { id: "login-form" },
    h("h1", {}, "Log in"),
    field("login-username", "User name", h("input", { autocomplete: "username", required: true })),
    field("login-password", "Password", h("input", { type: "password", autocomplete: "current-password", required: true })),
    h("div", { class: "error", id: "login-form-error", role: "alert" }),
    h("button", { type: "submit" }, "Log in"));
  const value = (selector) => form.querySelector(selector).value;
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const r = await call("POST", "/api/v1/auth/token", { username: value("#login-username"), password: value("#login-password") }, { form: true });
    if (r.status === 403) { view.replaceChildren(newPasswordForm(value("#login-username"), value("#login-password"))); return; }
    if (r.status !== 200) { form.querySelector("#login-form-error").textContent = r.status === 429 ? r.data?.detail : "Wrong user name or password."; return; }
    setToken(r.data.access_token);
    location.hash = "#/patients";
  });
  view.append(h("section", {}, form));
  form.querySelector("#login-username").focus();
}

function newPasswordForm(username, current) {
  const form = h("form", { id: "password-change-form", novalidate: true },
    h("h1", {}, "Choose a new password"),
    h("p", {}, `An administrator requires ${username} to choose a new password before logging in.`),
    field("newpw-new_password", "New password", h("input", { type: "password", autocomplete: "new-password" }),
      { help: "At least 12 characters, not a common password, not the current one." }),
    field("newpw-repeat", "The new password again", h("input", { type: "password", autocomplete: "new-password" })),
    h("div", { class: "error", id: "newpw-form-error", role: "alert" }),
    h("button", { type: "submit", id: "change-password" }, "Change the password and log in"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const fresh = form.querySelector("#newpw-new_password").value;
    form.querySelectorAll(".error").forEach((x) => { x.textContent = ""; });
    if (fresh !== form.querySelector("#newpw-repeat").value) { form.querySelector("#newpw-repeat-error").textContent = "the two passwords differ"; return; }
    const r = await call("POST", "/api/v1/auth/password-change", { username, current_password: current, new_password: fresh });
    if (r.status === 422) { showErrors(form, r.data.detail, "newpw"); return; }
    if (r.status !== 200) { form.querySelector("#newpw-form-error").textContent = r.data?.detail || "The password could not be changed."; return; }
    setToken(r.data.access_token);
    location.hash = "#/patients";
  });
  setTimeout(() => form.querySelector("#newpw-new_password").focus(), 0);
  return h("section", {}, form);
}
