"""The clinician's guide's screenshots (docs/img/*.png), taken from the real web app so that
the manual shows what a surgeon sees.

Run by hand after the web app changes, from the checkout (not part of the test command: it
starts a server and plans a patient, some minutes on a 2-core machine):

    python3 docs/screenshots.py [--out docs/img]

It starts ``acldss serve`` with one worker on a temporary data folder (tests/service.py's
``Service``), makes an admin and a clinician, and drives Debian's headless Chromium
(/usr/bin/chromium through Playwright with tests/chromium.py's arguments; no browser is
downloaded) through every step the guide describes: the log-in, the new-patient form, the
examination, the calibration, the plan's recommendation and curves, the ranking and heat map,
the footprint map with a dragged tunnel, the 3D viewer, the report step and the admin's Users
and Audit log pages. Each picture is 1280 px wide, written with Pillow's PNG optimisation
where Pillow is installed (a palette of 256 colours if that is still over 300 kB). Every wait
is on something the page shows, not on a fixed delay.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from chromium import CHROMIUM_ARGS, settled_picture  # noqa: E402
from service import Service, environment, free_port  # noqa: E402

WIDTH, HEIGHT = 1280, 900
MAX_BYTES = 300_000
PASSWORD = "a-long-password"
CLINICIAN, ADMIN = "dr-lee", "admin"
PATIENT = {"code": "KNEE-042", "birth_year": "1993", "sex": "male", "injured_side": "right", "height_m": "1.75",
           "mass_kg": "74", "mri-pcl_length_mm": "35"}
# anterior translation (mm) at the Lachman form's load levels (0, 30, 67, 89, 134 N)
INJURED_LACHMAN = ["0", "3.3", "7.4", "9.0", "11.8"]
HEALTHY_LACHMAN = ["0", "1.9", "3.4", "3.9", "4.7"]
PLAN_TENSIONS = "40, 60"  # with both bundle kinds: 36 candidates, enough for a ranking beyond its top ten
CALIBRATION_STARTS = "4"
JOB_LIMIT_S = 1800  # a calibration or a plan on a loaded 2-core machine


def until(page, expression: str, timeout_s: float = 60) -> None:
    """Polls ``expression`` in the page (its Content-Security-Policy forbids wait_for_function's eval)."""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate(expression):
        if time.monotonic() > deadline:
            raise TimeoutError(f"never true: {expression}")
        page.wait_for_timeout(100)


def optimise_png(path: Path) -> None:
    """Pillow's smallest lossless PNG; a 256-colour palette where that is still too big."""
    try:
        from PIL import Image
    except ImportError:  # the screenshot as Chromium wrote it
        return
    with Image.open(path) as image:
        image = image.convert("RGB")
    image.save(path, optimize=True)
    if path.stat().st_size > MAX_BYTES:
        image.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(path, optimize=True)


class Camera:
    """Screenshots of the page, full width, each of the viewport or of one element's band."""

    def __init__(self, out: Path):
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self.taken: list[Path] = []

    def shoot(self, page, name: str, band: str | None = None, through: str | None = None, pad: int = 12) -> None:
        """The viewport; or the page's band around the element ``band``; or from the page's top
        (the header and the patient's steps) to the bottom of ``through``. No focus ring and
        no pointer over a plot (Plotly's toolbar shows under the pointer)."""
        path = self.out / f"{name}.png"
        page.evaluate("document.activeElement?.blur()")
        page.mouse.move(0, 0)
        until(page, "[...document.querySelectorAll('.modebar-group')].every((m) => getComputedStyle(m).opacity === '0')")
        if band is None and through is None:
            page.screenshot(path=str(path))
        else:
            box = page.eval_on_selector(band or through, """(e) => { const r = e.getBoundingClientRect();
                return {top: r.top + window.scrollY, bottom: r.bottom + window.scrollY}; }""")
            top = 0 if through else max(box["top"] - pad, 0)
            page.screenshot(path=str(path), full_page=True,
                            clip={"x": 0, "y": top, "width": WIDTH, "height": box["bottom"] + pad - top})
        optimise_png(path)
        self.taken.append(path)
        print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {path.stat().st_size // 1000} kB",
              flush=True)


def log_in(page, url: str, username: str) -> None:
    page.goto(f"{url}/")
    page.wait_for_selector("#login-form")
    page.fill("#login-username", username)
    page.fill("#login-password", PASSWORD)


def new_patient(page, camera: Camera) -> None:
    page.click("#new-patient")
    page.wait_for_selector("#patient-form")
    for key, value in PATIENT.items():
        selector = f"#{key}" if key.startswith("mri-") else f"#patient-{key}"
        if key in ("sex", "injured_side"):
            page.select_option(selector, value)
        else:
            page.fill(selector, value)
    camera.shoot(page, "new-patient", through="#patient-form")
    page.click("#patient-form button[type=submit]")
    page.wait_for_selector("#exam-form")


def enter_lachman(page, knee: str, readings: list[str], saved: int) -> None:
    page.select_option("#exam-knee", knee)
    for row, value in zip(page.query_selector_all("#exam-rows tr"), readings, strict=True):
        row.query_selector(".reading").fill(value)
    page.click("#save-exam")
    until(page, f"document.querySelectorAll('#exam-saved li').length === {saved}")


def examination(page, camera: Camera) -> None:
    enter_lachman(page, "contralateral", HEALTHY_LACHMAN, 1)
    enter_lachman(page, "injured", INJURED_LACHMAN, 2)  # the form left showing the injured knee's test
    camera.shoot(page, "examination", "#step-exam-panel")


def calibration(page, camera: Camera) -> None:
    page.click("#step-calibration")
    page.fill("#calibration-starts", CALIBRATION_STARTS)
    page.click("#calibrate")
    page.wait_for_selector("#calibration-rms", timeout=JOB_LIMIT_S * 1000)
    page.wait_for_selector("#fit-plot .xtitle")
    camera.shoot(page, "calibration", "#step-calibration-panel")


def plan(page, camera: Camera) -> None:
    page.click("#step-plan")
    page.fill("#plan-tensions", PLAN_TENSIONS)
    page.click("#start-plan")
    page.mouse.move(0, 0)  # not over the plots that take the button's place
    page.wait_for_selector("#recommendation-sentence", timeout=JOB_LIMIT_S * 1000)
    until(page, "document.querySelectorAll('#ranking-table tbody tr').length === 10")
    for plot in ("strain-plot", "lachman-plot", "heatmap-plot"):
        page.wait_for_selector(f"#{plot} .xtitle")
    page.evaluate("document.getElementById('plan-options').open = false")  # folded, as on reopening the plan
    camera.shoot(page, "plan-recommendation", "#recommendation")
    camera.shoot(page, "plan-ranking", "#ranking")


def drag_the_tunnel(page, camera: Camera) -> None:
    page.wait_for_selector("#footprint-map #whatif-tunnel")
    until(page, "document.getElementById('whatif-anterior').value !== ''")  # the map drawn, the tunnel placed
    page.query_selector("#footprint").scroll_into_view_if_needed()  # the mouse acts in the viewport
    box = page.query_selector("#whatif-tunnel").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    for step in range(1, 11):  # a drag, as a hand makes it: up (anterior) and to the right (lateral)
        page.mouse.move(x + 3 * step, y - 3 * step)
    page.mouse.up()
    until(page, "document.getElementById('whatif-numbers').textContent.startsWith('[')", timeout_s=120)
    until(page, "!document.getElementById('whatif-add').disabled", timeout_s=120)
    camera.shoot(page, "footprint-drag", "#footprint")


def viewer(page, camera: Camera, viewer_url: str) -> None:
    page.click("#open-viewer")
    page.wait_for_selector("#viewer-box iframe", timeout=120_000)
    deadline = time.monotonic() + 180
    while not (frames := [f for f in page.frames if f.url.startswith(viewer_url)]) or \
            not frames[0].query_selector("canvas") or not frames[0].query_selector(".u-legend"):
        if time.monotonic() > deadline:
            raise TimeoutError("the viewer never drew its scene and plot")
        page.wait_for_timeout(250)
    frame = frames[0]
    page.query_selector("#viewer-box").scroll_into_view_if_needed()
    box = page.query_selector("#viewer-box iframe").bounding_box()
    crop = (slice(int(box["y"]), int(box["y"] + box["height"])), slice(int(box["x"]), int(box["x"] + box["width"])))
    with tempfile.TemporaryDirectory() as scratch:  # the knee drawn and still before each picture
        drawn = settled_picture(page, Path(scratch) / "settling.png", crop=crop, timeout_s=180)
        toast = "#webgl-software-rendering .mantine-Notification-closeButton"  # SwiftShader's, not a GPU's
        if frame.query_selector(toast):
            frame.click(toast)
            frame.wait_for_selector(toast, state="detached")
        frame.get_by_role("button", name="Anterior", exact=True).click()  # the joint from the front
        settled_picture(page, Path(scratch) / "settling.png", crop=crop, unlike=drawn, timeout_s=180)
        frame.get_by_text("Candidate", exact=True).scroll_into_view_if_needed()  # the panel from its top
        settled_picture(page, Path(scratch) / "settling.png", crop=crop, timeout_s=60)
    camera.shoot(page, "viewer", "#viewer-box iframe", pad=0)


def report(page, camera: Camera) -> None:
    page.click("#step-report")
    until(page, "!document.getElementById('step-report-panel').hidden")
    camera.shoot(page, "report", through="#step-report-panel")


def admin_pages(browser, url: str, camera: Camera) -> None:
    page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
    log_in(page, url, ADMIN)
    page.press("#login-password", "Enter")
    page.wait_for_selector("#patient-table")
    page.click("#nav a[href='#/admin/users']")
    page.wait_for_selector(f"#users-table tr[data-username='{CLINICIAN}']")
    camera.shoot(page, "admin-users", through="#view")
    page.click("#nav a[href='#/admin/audit']")
    page.wait_for_selector("#audit-table tbody tr:nth-child(8)")
    camera.shoot(page, "admin-audit", through="#audit-table tbody tr:nth-child(8)")
    page.close()


def take(service: Service, camera: Camera) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
            log_in(page, service.url, CLINICIAN)
            camera.shoot(page, "login", through="#login-form")
            page.press("#login-password", "Enter")
            page.wait_for_selector("#patient-table")
            new_patient(page, camera)
            examination(page, camera)
            calibration(page, camera)
            plan(page, camera)
            drag_the_tunnel(page, camera)
            viewer(page, camera, service.viewer_url)
            report(page, camera)
            admin_pages(browser, service.url, camera)
        finally:
            browser.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img", help="where the PNGs go (default docs/img)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="acldss-screenshots-") as data:
        service = Service(environment(Path(data), "sqlite"), free_port())
        try:
            service.serve(workers=1)
            service.user(ADMIN, "admin", PASSWORD)
            service.user(CLINICIAN, "clinician", PASSWORD)
            take(service, Camera(args.out))
        finally:
            service.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
