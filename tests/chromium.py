"""Debian's headless Chromium for the browser tests, and waits on what the page shows
rather than on fixed delays."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from paths import ARTIFACTS

# as root, headless, with no network of its own; WebGL (viser) on SwiftShader
CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


def drawn_share(picture: np.ndarray) -> float:
    """The share of a picture's pixels that are not the page's white background."""
    return float(np.mean(np.abs(picture - 255.0).sum(axis=2) > 30))


def settled_picture(page, path: Path, crop=(slice(150, 650), slice(100, 650)), unlike: np.ndarray | None = None,
                    timeout_s: float = 60.0) -> np.ndarray:
    """A screenshot of ``crop`` once the scene has settled: something drawn, two shots in a
    row alike (the camera's motion and the mesh uploads over), and unlike ``unlike`` (the
    picture before a click) where given."""
    from PIL import Image

    deadline, last = time.monotonic() + timeout_s, None
    while True:
        page.screenshot(path=str(path))
        picture = np.asarray(Image.open(path).convert("RGB"), dtype=float)[crop]
        settled = (last is not None and np.abs(picture - last).mean() < 0.5 and drawn_share(picture) > 0.01
                   and (unlike is None or np.abs(picture - unlike).mean() > 2.0))
        if settled:
            return picture
        assert time.monotonic() < deadline, f"the picture never settled: {path.name}"
        last = picture
        page.wait_for_timeout(250)


def until(page, expression: str, timeout_s: float = 30) -> None:
    """Polls ``expression`` from here: Playwright's wait_for_function evaluates it with eval in
    the page, which the web app's Content-Security-Policy (rightly) forbids."""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate(expression):
        assert time.monotonic() < deadline, f"never true: {expression}"
        page.wait_for_timeout(100)


def screenshot(page, name: str) -> None:
    """The whole page as tests/artifacts/<name>.png, for a person to look at after the run."""
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)
