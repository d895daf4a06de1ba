"""The service's two origins.  The web app and API answer on one listener; the 3D viewer
on a second (its own port, so its own origin): viser's client needs inline and evaluated
script, and on the app's origin that script could read the clinician's token from the
app's sessionStorage or call the API with it.  Across origins the browser forbids both.

Behind a reverse proxy that gives each listener its own host name, ACLDSS_APP_ORIGIN and
ACLDSS_VIEWER_ORIGIN name the public origins; otherwise each is the request's own host
with the other listener's port."""

from __future__ import annotations

from ..config import settings


def _host(scope) -> tuple[str, str]:
    """The scheme and host name (without port) the browser used for this request."""
    host = dict(scope["headers"]).get(b"host", b"").decode("latin-1")
    if host.startswith("["):  # an IPv6 address: [::1]:8000
        name = host[: host.index("]") + 1]
    else:
        name = host.rsplit(":", 1)[0] if ":" in host else host
    scheme = "https" if scope.get("scheme") in ("https", "wss") else "http"
    return scheme, name or "127.0.0.1"


def on_viewer_listener(scope) -> bool:
    server = scope.get("server")
    return server is not None and server[1] == settings().viewer_port


def viewer_origin(scope) -> str:
    if settings().viewer_origin:
        return settings().viewer_origin
    scheme, name = _host(scope)
    return f"{scheme}://{name}:{settings().viewer_port}"


def app_origin(scope) -> str:
    if settings().app_origin:
        return settings().app_origin
    scheme, name = _host(scope)
    return f"{scheme}://{name}:{settings().port}"
