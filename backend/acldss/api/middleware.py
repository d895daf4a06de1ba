"""The ASGI middleware every answer passes: a cap on request bodies (413) and the security
headers (Content-Security-Policy per kind of page, nosniff, no referrer, framing by this
origin only, no caching of patient data)."""

from __future__ import annotations

from fastapi import HTTPException, status
from fastapi.responses import JSONResponse


class BodyLimit:
    """Refuses request bodies over ``limit`` bytes with 413 before they are read whole: by
    their Content-Length at once, and a chunked body as soon as it passes the limit."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    def _too_large(self) -> HTTPException:
        return HTTPException(status.HTTP_413_REQUEST_ENTITY_TOO_LARGE,
                             f"the request body is larger than {self.limit} bytes")

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope["headers"]).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > self.limit:
            error = self._too_large()
            return await JSONResponse({"detail": error.detail}, status_code=error.status_code)(scope, receive, send)
        received = 0

        async def counted():
            # raised inside the route's body parsing, so FastAPI answers it like any HTTPException
            nonlocal received
            message = await receive()
            received += len(message.get("body", b""))
            if received > self.limit:
                raise self._too_large()
            return message

        await self.app(scope, counted, send)


# the web app: its own files only (no inline script anywhere in frontend/), Plotly from
# /vendor/; Plotly needs no eval (its one Function() is a fallback for browsers without
# globalThis) but sets inline styles on its SVG, hence style-src 'unsafe-inline'
APP_POLICY = ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
              "connect-src 'self'; frame-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
              "frame-ancestors 'self'")
# viser's client is one inline script that unpacks WebAssembly and injects its bundle as
# inline module script and style, then talks over a websocket: it works only with these
VIEWER_POLICY = ("default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob:; "
                 "worker-src 'self' blob:; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
                 "font-src 'self' data:; connect-src 'self' ws: wss: data: blob:; object-src 'none'; "
                 "base-uri 'self'; frame-ancestors 'self'")
# FastAPI's /docs and /redoc pages: an inline script and the Swagger UI / ReDoc bundles from jsDelivr
DOCS_POLICY = ("default-src 'self'; script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
               "style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net https://fonts.googleapis.com; "
               "font-src 'self' https://fonts.gstatic.com; img-src 'self' data: https://fastapi.tiangolo.com; "
               "worker-src 'self' blob:; object-src 'none'; frame-ancestors 'self'")


def _policy(path: str) -> str:
    if path.startswith("/viewer/"):
        return VIEWER_POLICY
    if path in ("/docs", "/redoc", "/docs/oauth2-redirect"):
        return DOCS_POLICY
    return APP_POLICY


class SecurityHeaders:
    """Adds the headers every answer carries: a Content-Security-Policy for the page it may
    be, no MIME sniffing, no referrer, framing by this origin only; API and viewer answers
    (patient data) are never stored by a browser or a proxy."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        path = scope["path"]
        extra = [(b"content-security-policy", _policy(path).encode()), (b"x-content-type-options", b"nosniff"),
                 (b"referrer-policy", b"no-referrer"), (b"x-frame-options", b"SAMEORIGIN")]
        if path.startswith(("/api/", "/viewer/")):
            extra.append((b"cache-control", b"no-store"))

        async def with_headers(message):
            if message["type"] == "http.response.start":
                names = {name for name, _ in extra}
                message["headers"] = [h for h in message.get("headers", []) if h[0].lower() not in names] + extra
            await send(message)

        await self.app(scope, receive, with_headers)
