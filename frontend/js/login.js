// The log-in view (#/login): user name and password for a token, kept for the session.

import { call, setToken } from "./api.js";
import { field, h } from "./dom.js";

export function loginView(view) {
  const form = h("form", { id: "login-form" },
    h("h1", {}, "Log in"),
    field("login-username", "User name", h("input", { autocomplete: "username", required: true })),
    field("login-password", "Password", h("input", { type: "password", autocomplete: "current-password", required: true })),
    h("div", { class: "error", id: "login-form-error", role: "alert" }),
    h("button", { type: "submit" }, "Log in"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const r = await call("POST", "/api/v1/auth/token",
      { username: form.querySelector("#login-username").value, password: form.querySelector("#login-password").value }, { form: true });
    if (r.status !== 200) { form.querySelector("#login-form-error").textContent = "Wrong user name or password."; return; }
    setToken(r.data.access_token);
    location.hash = "#/patients";
  });
  view.append(h("section", {}, form));
  form.querySelector("#login-username").focus();
}
