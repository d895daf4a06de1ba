"""The clinician web app in a real headless Chromium against a started server with a worker:
the whole flow from log-in to plan result, a validation message, the plots' data."""

import time
from pathlib import Path

import numpy as np
import pytest
from chromium import CHROMIUM_ARGS, screenshot, until
from paths import SHARED

TRANSLATIONS = ["0", "3.3", "7.4", "9.0", "11.8"]


@pytest.fixture(scope="module")
def service(start_service):
    svc = start_service("web", ACLDSS_GAIT_TRIAL=str(SHARED / "testdata" / "gait"))
    svc.user("dr-web", "clinician")
    return svc


@pytest.fixture(scope="module")
def page(service):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1024, "height": 768})
        page.csp_violations = []  # the app's and the viewer frame's: the policies must let both work
        page.on("console", lambda m: "Content Security Policy" in m.text and page.csp_violations.append(m.text))
        yield page
        browser.close()


def api(page, path):
    return page.evaluate("""async (path) => {
        const r = await fetch(path, {headers: {Authorization: `Bearer ${sessionStorage.getItem("token")}`}});
        return await r.json(); }""", path)


def plot_data(page, element_id):
    return page.evaluate("(id) => document.getElementById(id).data.map(t => ({x: t.x, y: t.y, z: t.z}))", element_id)



def shot(page, name):
    screenshot(page, f"webapp-{name}")


def test_from_log_in_to_plan_result(service, page):
    page.goto(f"{service.url}/")
    page.wait_for_selector("#login-form")
    shot(page, "login")
    page.fill("#login-username", "dr-web")
    page.fill("#login-password", "a-long-password")
    page.keyboard.press("Enter")
    page.wait_for_selector("#patient-table")
    page.click("#new-patient")
    page.wait_for_selector("#patient-form")
    page.fill("#patient-code", "WEB-001")
    page.fill("#patient-birth_year", "1993")
    page.select_option("#patient-sex", "male")
    page.fill("#patient-height_m", "17.5")  # centimetres and metres mixed up
    page.fill("#patient-mass_kg", "74")
    page.click("#patient-form button[type=submit]")
    until(page, "document.getElementById('patient-height_m-error').textContent.length > 0")
    assert "less than" in page.text_content("#patient-height_m-error")
    shot(page, "patient-form-error")
    page.fill("#patient-height_m", "1.75")
    page.fill("#mri-pcl_length_mm", "35")
    page.click("#patient-form button[type=submit]")
    page.wait_for_selector("#exam-form")
    pid = int(page.evaluate("location.hash").split("/")[2])

    assert page.input_value("#exam-kind") == "lachman"
    for row, value in zip(page.query_selector_all("#exam-rows tr"), TRANSLATIONS, strict=True):
        row.query_selector(".reading").fill(value)
    assert plot_data(page, "exam-entry-plot")[0]["x"] == [float(v) for v in TRANSLATIONS]  # drawn as typed
    page.click("#save-exam")
    page.wait_for_selector("#exam-saved li")
    shot(page, "lachman")

    # four starts: with two, this patient's fit ends on the aMCL's, iMCL's and horns' search bounds
    # (0.52 mm RMS) and is refused; four fit it to 0.10 mm
    page.click("#step-calibration")  # the page's steps: examination, calibration, plan, report
    page.fill("#calibration-starts", "4")
    page.click("#calibrate")
    page.wait_for_selector("#calibration-rms", timeout=180_000)
    calibration = api(page, f"/api/v1/patients/{pid}/calibrations")["items"][0]
    result = api(page, calibration["result_url"])
    fit = plot_data(page, "fit-plot")
    assert fit[0]["x"] == [p["measured_mm"] for p in result["points"]]
    assert fit[1]["x"] == pytest.approx([p["fitted_mm"] for p in result["points"]])
    flagged = page.query_selector_all("#parameter-table .flag")
    assert len(flagged) == len(result["unidentifiable"])
    assert page.text_content("#test-fit-table tbody tr .rms") == f"{result['tests'][0]['rms']:.2f} mm"
    shot(page, "calibration")

    page.click("#step-plan")
    page.fill("#plan-tensions", "40")
    page.click("#start-plan")
    page.wait_for_selector("#ranking-table tbody tr", timeout=240_000)
    plans = api(page, f"/api/v1/patients/{pid}/plans")["items"]
    plan = api(page, plans[0]["result_url"])
    assert len(page.query_selector_all("#ranking-table tbody tr")) == 10  # the top ten, the rest on request
    page.click("#ranking-toggle")
    assert len(page.query_selector_all("#ranking-table tbody tr")) == len(plan["candidates"]) == 18
    best = plan["candidates"][0]
    strain = plot_data(page, "strain-plot")
    assert strain[1]["y"] == pytest.approx([100 * s for s in best["curves"]["strain"]["graft_AM"]])  # in per cent
    lachman = plot_data(page, "lachman-plot")
    assert lachman[2]["x"] == pytest.approx(best["curves"]["lachman"]["anterior_translation_mm"])
    assert lachman[0]["x"] == pytest.approx(plan["reference"]["curves"]["lachman"]["anterior_translation_mm"])
    heat = plot_data(page, "heatmap-plot")[0]
    assert len(heat["z"]) == 9 and len(heat["z"][0]) == 11
    assert best["strain_error"]["aMCL"] in [row[4] for row in heat["z"]]
    # the measured walk's interval where the candidate walked, the schematic sweep's peak said so where not
    rows = {r.get_attribute("data-id"): r for r in page.query_selector_all("#ranking-table tbody tr")}
    walked = [c for c in plan["candidates"] if c["activities"]["gait"]["measured"]]
    assert walked
    if len(walked) < len(plan["candidates"]):
        assert "candidates found no pose under the walk's loads" in plan["gait_note"]
    for candidate in (best, walked[0]):
        gait = candidate["activities"]["gait"]
        shown = rows[candidate["id"]].query_selector(".gait-cell").text_content()
        if gait["measured"]:
            low, high = gait["peak_graft_strain_interval"]
            assert shown == f"{low * 100:.1f}–{high * 100:.1f} %"
        else:
            assert shown == f"{gait['peak_graft_strain'] * 100:.1f} % (schematic)"
    shot(page, "plan")

    page.click("#ranking-table th:nth-child(3) button")  # sort by strain error, then reverse
    page.click("#ranking-table th:nth-child(3) button")
    first = page.get_attribute("#ranking-table tbody tr:first-child", "data-id")
    assert first == plan["candidates"][-1]["id"]
    page.focus("#ranking-table tbody tr:nth-child(2)")
    page.keyboard.press("Enter")  # choose a candidate by keyboard
    chosen = page.get_attribute("#ranking-table tbody tr.selected", "data-id")
    assert chosen == page.get_attribute("#ranking-table tbody tr:nth-child(2)", "data-id")
    assert page.text_content("#candidate-why").startswith("Ranked")

    page.click("#step-report")
    with page.expect_download() as download:
        page.click("#download-report")
    report = download.value
    assert Path(report.path()).read_bytes()[:4] == b"%PDF" and report.suggested_filename.endswith(".pdf")
    page.click("#step-plan")

    connected = []  # viser's client logs its connection in the frame's console
    page.on("console", lambda m: m.text.startswith("Connected!") and connected.append(m.text))
    page.click("#open-viewer")
    page.wait_for_selector("#viewer-box iframe")
    assert page.get_attribute("#viewer-box iframe", "src").startswith(f"{service.viewer_url}/viewer/")
    deadline = time.monotonic() + 60
    while not connected:  # the frame's client reached its viser server through the API's relay
        assert time.monotonic() < deadline, "the viewer frame never connected"
        page.wait_for_timeout(100)
    shot(page, "plan-viewer")
    assert not page.csp_violations
    frame = next(f for f in page.frames if f.url.startswith(service.viewer_url))
    reach = frame.evaluate("""() => {
        let parent; try { parent = window.parent.sessionStorage.getItem("token"); } catch (e) { parent = e.name; }
        return {parent, own: sessionStorage.getItem("token")}; }""")
    assert reach == {"parent": "SecurityError", "own": None}  # the viewer's script cannot reach the token
    assert page.evaluate('sessionStorage.getItem("token")')  # which the app holds


def post(page, path, body):
    return page.evaluate("""async ([path, body]) => {
        const r = await fetch(path, {method: "POST", body: JSON.stringify(body), headers: {
            Authorization: `Bearer ${sessionStorage.getItem("token")}`, "Content-Type": "application/json"}});
        return await r.json(); }""", [path, body])


def test_dragging_the_tibial_tunnel_answers_with_its_candidate(service, page):
    """On the plan's footprint map the surgeon drags the tunnel; the numbers under the map
    become those of the new position, the same as the REST what-if gives for it, and the
    candidate joins the ranking."""
    patients = api(page, "/api/v1/patients?code=WEB-001")["items"]
    pid = patients[0]["id"]
    page.goto(f"{service.url}/#/patients/{pid}")
    page.wait_for_selector("#footprint-map #whatif-tunnel", timeout=60_000)
    plan_job = api(page, f"/api/v1/patients/{pid}/plans")["items"][0]
    plan = api(page, plan_job["result_url"])
    best = plan["candidates"][0]
    page.query_selector("#footprint-map").scroll_into_view_if_needed()  # the mouse acts in the viewport
    box = page.query_selector("#whatif-tunnel").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    for step in range(1, 11):  # a drag, not a jump: ten positions sent, the newest answered
        page.mouse.move(x + 4 * step, y - 3 * step)
    page.mouse.up()
    until(page, "document.getElementById('whatif-numbers').textContent.startsWith('[')", timeout_s=60)
    until(page, "!document.getElementById('whatif-add').disabled", timeout_s=60)
    text = page.text_content("#whatif-numbers")
    # where the tunnel is, as the typed coordinates show it (the numbers round it to 0.1 mm)
    anterior, lateral = float(page.input_value("#whatif-anterior")), float(page.input_value("#whatif-lateral"))
    shown = [float(v) for v in text[1:text.index("]")].split(",")]
    assert shown == pytest.approx([anterior, lateral], abs=0.051)
    # up and to the right, as far as the plateau and the search disc let it go (the best candidate
    # may sit on an edge, where the tunnel slides along it); never where the server would refuse it
    moved = np.subtract([anterior, lateral], best["tibial_offset_mm"])
    assert moved[0] >= 0 and moved.sum() > 0
    assert "off the plateau" not in text and np.hypot(anterior, lateral) <= 10.83
    tension = {"pretension_n": best["pretension_n"], "fixation_flexion_deg": best["fixation_flexion_deg"]}
    rest = post(page, f"/api/v1/patients/{pid}/plans/{plan_job['job_id']}/what-if",
                {"bundles": best["kind"], "tibial_offset_mm": [anterior, lateral], "graft": best["graft"],
                 "femoral_offset_mm": best["femoral_offset_mm"], "tension": tension})
    assert f"strain error {rest['ranking_error']:.2f}," in text
    assert f"134 N {rest['lachman']['difference_from_intact_mm']:.1f} mm vs intact" in text
    strain = plot_data(page, "strain-plot")
    assert strain[1]["y"] == pytest.approx([100 * s for s in rest["curves"]["strain"]["graft_AM"]])  # the dragged one's
    shot(page, "what-if-drag")
    page.click("#ranking-toggle")  # every candidate, wherever the what-if ranks
    page.click("#whatif-add")
    page.wait_for_selector("#ranking-table tbody tr[data-id$='(what-if)']")
    assert len(page.query_selector_all("#ranking-table tbody tr")) == len(plan["candidates"]) + 1
    page.reload()  # the server keeps it with the plan
    page.wait_for_selector("#ranking-toggle", timeout=60_000)
    until(page, "document.querySelector('#ranking-toggle').textContent.includes(' 19 ')", timeout_s=60)
    page.click("#ranking-toggle")
    page.wait_for_selector("#ranking-table tbody tr[data-id$='(what-if)']", timeout=60_000)
    added = api(page, f"/api/v1/patients/{pid}/plans/{plan_job['job_id']}/candidates")
    assert [a["candidate"]["ranking_error"] for a in added] == [pytest.approx(rest["ranking_error"])]

    page.click("#optimise")  # the best position as a job, drawn with its region on the map
    until(page, "document.getElementById('optimum-summary').textContent.length > 0", timeout_s=300)
    finished = api(page, "/api/v1/jobs?status=succeeded&limit=500")["items"]
    optimum = api(page, next(j for j in reversed(finished) if j["kind"] == "optimise")["result_url"])
    drawn = [[float(v) for v in point.split(",")] for point in
             page.get_attribute("#footprint-map .optimum-region", "points").split()]
    expected = [[lateral, -anterior] for anterior, lateral in optimum["region_tibial_mm"]]
    assert np.allclose(drawn, expected)
    assert page.get_attribute("#footprint-map .optimum-site", "visibility") == "visible"
    assert "against the grid's best" in page.text_content("#optimum-summary")
    shot(page, "optimise-region")
    assert not page.csp_violations


def test_patient_search_by_code(service, page):
    page.goto(f"{service.url}/#/patients")
    page.wait_for_selector("#patient-table")
    page.fill("#patient-search", "NOPE")
    until(page, "document.querySelectorAll('#patient-table tbody tr').length === 0")
    assert page.query_selector_all("#patient-table tbody tr") == []
    page.fill("#patient-search", "WEB")
    until(page, "document.querySelectorAll('#patient-table tbody tr').length === 1")
    rows = page.query_selector_all("#patient-table tbody tr")
    assert len(rows) == 1 and "WEB" in rows[0].text_content()
    shot(page, "patients")


def test_a_plan_under_uncertainty_shows_each_candidates_chance(service, page):
    """Planned over knees drawn from the calibration's uncertainty, each candidate's row
    carries its chance of being best as a bar as wide as that chance and its rank range,
    and the sentence on how sure the ranking is stands above it."""
    patients = api(page, "/api/v1/patients?code=WEB-001")["items"]
    page.goto(f"{service.url}/#/patients/{patients[0]['id']}/plan")
    page.wait_for_selector("#ranking-table tbody tr", timeout=60_000)
    page.click("#plan-options summary")  # folded away under the plan it made
    page.fill("#plan-tensions", "40")
    page.fill("#plan-uncertainty", "2")
    page.click("#start-plan")
    page.wait_for_selector("#uncertainty-summary", timeout=240_000)
    plans = api(page, f"/api/v1/patients/{patients[0]['id']}/plans")["items"]
    plan = api(page, plans[0]["result_url"])
    assert plan["uncertainty"]["samples"] == 2
    assert page.text_content("#uncertainty-summary") == plan["uncertainty"]["summary"]
    page.click("#ranking-toggle")
    shown = page.evaluate("""() => [...document.querySelectorAll('#ranking-table tbody tr')].map((r) => ({
        id: r.dataset.id, width: r.querySelector('.p-best .bar > span').style.width,
        range: r.querySelector('.rank-range').textContent.trim()}))""")
    expected = {c["id"]: c for c in plan["candidates"]}
    assert len(shown) == len(expected)
    for row in shown:
        candidate = expected[row["id"]]
        assert float(row["width"].rstrip("%")) == pytest.approx(candidate["p_best"] * 100, abs=0.05)
        assert row["range"] == "{}–{}".format(*candidate["rank_interval"])
    assert sum(c["p_best"] for c in plan["candidates"]) == pytest.approx(1.0)
    shot(page, "plan-uncertainty")


def test_every_kind_of_test_is_entered_in_its_own_terms(service, page):
    """The entry form's table of kinds is the API's: each kind's columns, devices and usual
    flexion; a valgus test with a moment beyond any device is refused under its points, a
    good one saved and listed in degrees, and removed again."""
    spec = api(page, "/openapi.json")["components"]["schemas"]
    kinds = page.evaluate("async () => (await import('/js/constants.js')).EXAM_KINDS")
    schemas = {s["properties"]["kind"]["const"]: s for name, s in spec.items()
               if name.endswith("ExamTest") and not name.startswith("Stored")}
    assert set(kinds) == set(schemas)
    for kind, table in kinds.items():
        schema = schemas[kind]
        point = spec[schema["properties"]["points"]["items"]["$ref"].split("/")[-1]]["properties"]
        assert set(point) == {table["load"], table["reading"]}, kind
        assert table["flexion"] == schema["properties"]["flexion_deg"]["default"], kind
        assert table["devices"] == schema["properties"]["device"]["enum"], kind
        assert table["minPoints"] == schema["properties"]["points"]["minItems"], kind

    patients = api(page, "/api/v1/patients?code=WEB-001")["items"]
    pid = patients[0]["id"]
    page.goto(f"{service.url}/#/patients/{pid}/exam")
    page.wait_for_selector("#exam-form")
    page.select_option("#exam-kind", "valgus_stress")
    assert page.input_value("#exam-flexion_deg") == "30"
    assert page.text_content("#exam-form thead th:first-child") == "Moment (N·m)"
    assert page.eval_on_selector_all("#exam-device option", "o => o.map(x => x.value)") == kinds["valgus_stress"]["devices"]
    page.select_option("#exam-knee", "contralateral")
    loads = page.query_selector_all("#exam-rows .load")
    loads[-1].fill("80")  # beyond any device
    for row, value in zip(page.query_selector_all("#exam-rows tr"), ["0", "1.1", "2.0", "2.8", "3.5"], strict=True):
        row.query_selector(".reading").fill(value)
    page.click("#save-exam")
    until(page, "document.getElementById('exam-points-error').textContent.length > 0")
    assert "moment_nm" in page.text_content("#exam-points-error")
    loads[-1].fill("10")
    page.click("#save-exam")
    page.wait_for_selector("#exam-saved li[data-kind=valgus_stress]")
    listed = page.text_content("#exam-saved li[data-kind=valgus_stress]")
    assert "Valgus stress, contralateral knee" in listed and "10 N·m → 3.5 °" in listed
    stored = api(page, f"/api/v1/patients/{pid}/exam-tests?kind=valgus_stress")["items"]
    assert [p["rotation_deg"] for p in stored[0]["points"]] == [0, 1.1, 2.0, 2.8, 3.5]
    shot(page, "exam-valgus")
    page.click("#exam-saved li[data-kind=valgus_stress] .remove-test")
    until(page, "document.querySelectorAll('#exam-saved li[data-kind=valgus_stress]').length === 0")
    assert api(page, f"/api/v1/patients/{pid}/exam-tests?kind=valgus_stress")["total"] == 0
