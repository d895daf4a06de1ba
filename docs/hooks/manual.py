"""MkDocs hook (mkdocs.yml `hooks:`): the manual's parts that are made from the code at build
time, so that they cannot drift from it. A page asks for a part with a line of its own,
`<!-- generated: NAME -->`; an unknown name fails the build."""

from __future__ import annotations

import re
from pathlib import Path

import cli_reference
import openapi_reference
import validation_figures
from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]
MARKER = re.compile(r"^<!-- generated: ([a-z-]+) -->$", re.MULTILINE)


def _architecture() -> str:
    return (ROOT / "ARCHITECTURE.md").read_text()


def _configuration() -> str:
    import acldss.config

    return "```text\n" + acldss.config.__doc__.strip() + "\n```\n"


PARTS = {
    "cli": cli_reference.markdown,
    "openapi": openapi_reference.markdown,
    "plausibility": validation_figures.table,
    "architecture": _architecture,
    "configuration": _configuration,
}


def on_files(files, config):
    """The files the generated parts link to: the OpenAPI document and the validation plot."""
    files.append(File.generated(config, "openapi.json", content=openapi_reference.document_json()))
    files.append(File.generated(config, "img/plausibility.svg", content=validation_figures.plot_svg()))
    return files


def on_page_markdown(markdown, page, config, files):
    def part(match: re.Match) -> str:
        name = match.group(1)
        if name not in PARTS:
            raise PluginError(f"{page.file.src_uri}: no generated part {name!r} (known: {', '.join(PARTS)})")
        return PARTS[name]()

    return MARKER.sub(part, markdown)
