"""OpenAPI completed with what routes do not declare themselves: the error codes every
route of a kind can answer, and the error body's shape."""

from __future__ import annotations

from fastapi import FastAPI

from .schemas import ERRORS, ErrorOut


def _common_errors(path: str, operation: dict) -> list[int]:
    """The codes any route of its kind can answer, whatever it declares itself."""
    codes = []
    if "security" in operation:
        codes.append(401)  # a missing, expired, revoked or disabled credential
    if "{" in path:
        codes.append(404)  # an unknown (or someone else's) id
    if "requestBody" in operation:
        codes += [400, 413]  # a body that is not text of its type; BodyLimit answers before any route runs
    if path.startswith("/api/"):
        codes.append(503)  # the database is down
    return codes


def document_common_errors(app: FastAPI) -> None:
    """Declares in OpenAPI the error codes every route of a kind can answer (a body's 400 and 413,
    a path id's 404, a credential's 401, the database's 503), so none is undocumented."""
    build = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            spec = build()
            spec["components"]["schemas"].setdefault(ErrorOut.__name__, ErrorOut.model_json_schema())
            schema_ref = {"$ref": f"#/components/schemas/{ErrorOut.__name__}"}
            for path, operations in spec["paths"].items():
                for operation in operations.values():
                    for code in _common_errors(path, operation):
                        operation["responses"].setdefault(str(code), {
                            "description": ERRORS[code], "content": {"application/json": {"schema": schema_ref}}})
            app.openapi_schema = spec
        return app.openapi_schema

    app.openapi = openapi
