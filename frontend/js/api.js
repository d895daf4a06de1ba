// The one client of the REST API (/api/v1): every request carries the session's token,
// and a refused token (401) ends the session.

export const token = () => sessionStorage.getItem("token");
export const setToken = (value) => sessionStorage.setItem("token", value);

// ends the session here and on the server (the token is revoked, not merely forgotten)
export function logout() {
  const bearer = token();
  if (bearer) fetch("/api/v1/auth/logout", { method: "POST", headers: { Authorization: `Bearer ${bearer}` }, keepalive: true });
  sessionStorage.removeItem("token");
  location.hash = "#/login";
}

export async function call(method, path, body, { form = false, headers = {} } = {}) {
  const bearer = token();
  const init = { method, headers: { ...headers } };
  if (bearer) init.headers.Authorization = `Bearer ${bearer}`;
  if (form) { init.body = new URLSearchParams(body); }
  else if (body !== undefined) { init.headers["Content-Type"] = "application/json"; init.body = JSON.stringify(body); }
  const response = await fetch(path, init);
  let data = null;
  try { data = await response.json(); } catch (_) { data = null; }
  if (response.status === 401 && !path.endsWith("/auth/token")) { logout(); }
  return { status: response.status, data };
}
