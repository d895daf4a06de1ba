"""The API reference, rendered from `create_app().openapi()` at build time: every route with
its parameters, body and answers, and every schema with its fields and bounds. The service
serves no /docs page (it would load scripts from a CDN into the app's origin); this page and
the document beside it (openapi.json) are its readable form."""

from __future__ import annotations

import json
import os
import re
import tempfile
from functools import cache

METHODS = ("get", "post", "put", "patch", "delete")
BOUNDS = (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="), ("exclusiveMaximum", "<"),
          ("minLength", "length >="), ("maxLength", "length <="), ("minItems", "items >="),
          ("maxItems", "items <="), ("pattern", "matches"))


@cache
def document() -> dict:
    """The OpenAPI document of an app built on the defaults: the builder's own ACLDSS_*
    settings (and data folder) must not leak into the manual."""
    from acldss.config import settings

    saved = {k: v for k, v in os.environ.items() if k.startswith("ACLDSS_")}
    with tempfile.TemporaryDirectory() as folder:
        for name in saved:
            del os.environ[name]
        os.environ["ACLDSS_DATA_DIR"] = folder
        settings.cache_clear()
        try:
            from acldss.api.app import create_app

            return create_app().openapi()
        finally:
            del os.environ["ACLDSS_DATA_DIR"]
            os.environ.update(saved)
            settings.cache_clear()


def document_json() -> str:
    return json.dumps(document(), indent=1) + "\n"


def _anchor(name: str) -> str:
    return "schema-" + re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower()


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _type(schema: dict) -> str:
    """A schema in a few words, named schemas linked to their section."""
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[1]
        return f"[{name}](#{_anchor(name)})"
    for key, joint in (("anyOf", " or "), ("oneOf", " or "), ("allOf", " and ")):
        if key in schema:
            return joint.join(_type(s) for s in schema[key])
    if "enum" in schema:
        return " \\| ".join(f"`{v}`" for v in schema["enum"])
    if "const" in schema:
        return f"`{schema['const']}`"
    kind = schema.get("type", "any")
    if kind == "array":
        items = schema.get("prefixItems")
        if items:
            return "[" + ", ".join(_type(s) for s in items) + "]"
        return f"array of {_type(schema.get('items', {}))}"
    if kind == "object" and "additionalProperties" in schema and isinstance(schema["additionalProperties"], dict):
        return f"object of {_type(schema['additionalProperties'])}"
    return kind + (f" ({schema['format']})" if "format" in schema else "")


def _bounds(schema: dict) -> str:
    parts = [f"{words} {schema[key]:g}" if isinstance(schema[key], float) else f"{words} `{schema[key]}`"
             for key, words in BOUNDS if key in schema]
    for option in schema.get("anyOf", []):
        part = _bounds(option)
        if part:
            parts.append(part)
    if "default" in schema:
        parts.append(f"default `{json.dumps(schema['default'])}`")
    return "; ".join(parts)


def _operation(method: str, path: str, operation: dict) -> list[str]:
    lines = [f"### {method.upper()} `{path}`", "", operation.get("summary", "") + ".", ""]
    if operation.get("description"):
        lines += [operation["description"].strip(), ""]
    parameters = operation.get("parameters", [])
    if parameters:
        lines += ["| parameter | in | required | type | bounds | description |", "|---|---|---|---|---|---|"]
        lines += [f"| `{p['name']}` | {p['in']} | {'yes' if p.get('required') else ''} | {_type(p.get('schema', {}))} "
                  f"| {_cell(_bounds(p.get('schema', {})))} | {_cell(p.get('description', ''))} |" for p in parameters]
        lines.append("")
    for media, body in operation.get("requestBody", {}).get("content", {}).items():
        lines += [f"Body ({media}): {_type(body.get('schema', {}))}.", ""]
    lines += ["| answer | means | body |", "|---|---|---|"]
    for code, answer in operation.get("responses", {}).items():
        bodies = ", ".join(_type(c["schema"]) for c in answer.get("content", {}).values() if "schema" in c)
        lines.append(f"| {code} | {_cell(answer.get('description', ''))} | {bodies} |")
    return [*lines, ""]


def _schema(name: str, schema: dict) -> list[str]:
    lines = [f"### {name} {{#{_anchor(name)}}}", ""]
    if schema.get("description"):
        lines += [_cell(schema["description"]), ""]
    properties = schema.get("properties")
    if not properties:
        return [*lines, f"{_type(schema)}" + (f" ({_bounds(schema)})" if _bounds(schema) else "") + ".", ""]
    required = set(schema.get("required", []))
    lines += ["| field | required | type | bounds | description |", "|---|---|---|---|---|"]
    lines += [f"| `{field}` | {'yes' if field in required else ''} | {_type(s)} | {_cell(_bounds(s))} "
              f"| {_cell(s.get('description', ''))} |" for field, s in properties.items()]
    return [*lines, ""]


def markdown() -> str:
    spec = document()
    lines = [f"OpenAPI {spec['openapi']}, {spec['info']['title']} {spec['info']['version']}: "
             "the whole document is [openapi.json](openapi.json).", ""]
    tags: dict[str, list] = {}
    for path, operations in spec["paths"].items():
        for method in METHODS:
            if method in operations:
                tags.setdefault((operations[method].get("tags") or ["other"])[0], []).append((method, path))
    for tag, routes in tags.items():
        lines += [f"## {tag.capitalize()}", ""]
        for method, path in routes:
            lines += _operation(method, path, spec["paths"][path][method])
    lines += ["## Schemas", ""]
    for name, schema in sorted(spec["components"]["schemas"].items()):
        lines += _schema(name, schema)
    return "\n".join(lines)
