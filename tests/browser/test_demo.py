"""A newcomer's first run: ``acldss demo`` started as the README says, its printed password
typed into the web app in Chromium, and an example patient's plan (the ranking and the 3D
viewer's link) shown once the local workers have calibrated and planned it."""

import time

import pytest
from acldss.demo import wait_ready
from chromium import CHROMIUM_ARGS, screenshot
from demo_service import PASSWORD_LINE, SEEDED_WITHIN_S, demo_service, start_demo


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    service = demo_service(tmp_path_factory.mktemp("real-data"))
    running = start_demo(service, tmp_path_factory.mktemp("demo"))
    yield running
    service.stop()


def api(page, path):
    return page.evaluate("""async (path) => {
        const r = await fetch(path, {headers: {Authorization: `Bearer ${sessionStorage.getItem("token")}`}});
        return await r.json(); }""", path)


def planned_patient(page, timeout_s: float) -> tuple[int, dict]:
    """The first example patient with a finished plan, asked of the API as the logged-in
    clinician until there is one: (its id, the plan)."""
    deadline = time.monotonic() + timeout_s
    while True:
        for patient in api(page, "/api/v1/patients")["items"]:
            done = [p for p in api(page, f"/api/v1/patients/{patient['id']}/plans")["items"] if p["result_url"]]
            if done:
                return patient["id"], api(page, done[0]["result_url"])
        assert time.monotonic() < deadline, "no example patient was planned in time"
        page.wait_for_timeout(3000)


def test_the_demo_shows_a_newcomer_a_planned_patient(demo):
    from playwright.sync_api import sync_playwright

    password = demo.password()
    url = PASSWORD_LINE.search(demo.wait_for(PASSWORD_LINE, 0)).group(1)
    assert url == f"{demo.service.url}/"
    wait_ready(demo.service.url)  # the password is printed before the server listens
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1024, "height": 768})
        page.goto(url, timeout=120_000)
        page.wait_for_selector("#login-form", timeout=120_000)  # the service answers once its processes are up
        page.fill("#login-username", "demo")
        page.fill("#login-password", password)
        page.keyboard.press("Enter")
        page.wait_for_selector("#patient-table", timeout=60_000)

        pid, plan = planned_patient(page, SEEDED_WITHIN_S)
        page.goto(f"{url}#/patients")
        page.reload()  # the list as it is now (the seeding may have begun after the log-in)
        page.wait_for_selector("#patient-table tbody tr", timeout=60_000)
        codes = [row.query_selector("td").text_content().strip()
                 for row in page.query_selector_all("#patient-table tbody tr")]
        assert sorted(codes) == ["P-001", "P-201"]
        page.goto(f"{url}#/patients/{pid}")
        page.wait_for_selector("#ranking-table tbody tr", timeout=60_000)
        ranked = [r.get_attribute("data-id") for r in page.query_selector_all("#ranking-table tbody tr")]
        assert ranked[0] == plan["candidates"][0]["id"]
        assert ranked == [c["id"] for c in plan["candidates"][: len(ranked)]]
        screenshot(page, "demo-plan")

        page.click("#open-viewer")
        page.wait_for_selector("#viewer-box iframe", timeout=60_000)
        assert page.get_attribute("#viewer-box iframe", "src").startswith(f"{demo.service.viewer_url}/viewer/")
        browser.close()
