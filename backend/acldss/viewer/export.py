"""A self-contained scene file: viser's client page with the scene's recording embedded
(``window.__VISER_EMBED_DATA__``), for reports and offline sharing."""

from __future__ import annotations

import base64
from pathlib import Path

import viser

from ..planning.result import PlanResult
from .app import PlanViewer

CLIENT_PAGE = Path(viser.__file__).parent / "client" / "build" / "index.html"


def export_html(plan: PlanResult, out: str | Path) -> Path:
    viewer = PlanViewer(plan, port=0)
    try:
        recording = viewer.server.get_scene_serializer().serialize()
    finally:
        viewer.stop()
    page = CLIENT_PAGE.read_text()
    embed = f'<script>window.__VISER_EMBED_DATA__ = "{base64.b64encode(recording).decode()}";</script>'
    out = Path(out)
    out.write_text(page.replace("<head>", "<head>" + embed, 1))
    return out
