"""The patient's page as a surgeon reads it, in a real headless Chromium against a started
server: its four steps, the recommendation in words above the ranking (the top ten, the rest
on request), every plot's axis titles with units (the 3D viewer's flexion in degrees, not
clock times), the tunnel placed by the arrow keys and by typed coordinates with the what-if
answering, and the page printed with every step and no controls."""

import re
import time

import pytest
from chromium import CHROMIUM_ARGS, screenshot, until
from paths import ARTIFACTS
from service import INJURED, PATIENT, planned_patient

# 12 candidates: more than the ten the ranking shows at first
PLAN = {"options": {"bundles": ["single"], "tibial_offsets_mm": [[0, 0], [-3, 0], [3, 0], [0, 3], [0, -3], [-5, 2]],
                    "tensions": [{"pretension_n": 20}, {"pretension_n": 40}]}}
CODE = re.compile(r"\b(sb|db|am)-t\d+")  # a candidate's id, which no person should have to read
AXES = {"exam-entry-plot": ("Anterior translation (mm)", "Force (N)"),
        "fit-plot": ("anterior tibial translation (mm)", "anterior force (N)"),
        "strain-plot": ("knee flexion (°)", "ligament strain (%)"),
        "lachman-plot": ("anterior tibial translation (mm)", "anterior force (N)"),
        "heatmap-plot": ("ligament bundle", "tibial offset [anterior, lateral] (mm)")}


@pytest.fixture(scope="module")
def service(start_service):
    return start_service("plan-page")


@pytest.fixture(scope="module")
def planned(service):
    doctor, pid, job = planned_patient(service, "dr-plan", PATIENT, INJURED, PLAN)
    return {"pid": pid, "job": job, "plan": doctor.get(job["result_url"]).json(), "client": doctor}


@pytest.fixture(scope="module")
def page(service, planned):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1100, "height": 900})
        page.goto(f"{service.url}/")
        page.fill("#login-username", "dr-plan")
        page.fill("#login-password", "a-long-password")
        page.keyboard.press("Enter")
        page.wait_for_selector("#patient-table")
        yield page
        browser.close()



def shot(page, name):
    screenshot(page, f"plan-page-{name}")


def open_plan(page, service, planned):
    page.goto(f"{service.url}/#/patients/{planned['pid']}")  # no step named: the plan, as there is one
    page.wait_for_selector("#recommendation-sentence", timeout=60_000)
    until(page, "document.querySelectorAll('#ranking-table tbody tr').length > 0")


def test_the_plan_step_leads_with_the_recommendation_in_words(service, page, planned):
    open_plan(page, service, planned)
    plan = planned["plan"]
    best, second = plan["candidates"][:2]
    assert page.get_attribute("#step-plan", "aria-current") == "step"
    assert [page.is_visible(f"#step-{s}-panel") for s in ("exam", "calibration", "plan", "report")] == \
        [False, False, True, False]
    sentence = page.text_content("#recommendation-sentence")
    assert sentence == best["name"]
    assert sentence.startswith("single bundle, patellar tendon, tibial tunnel ")
    assert f"{best['tibial_position_pct']['anterior_posterior']:.0f} % AP" in sentence
    assert sentence.endswith(f"femoral tunnel at the native site, {best['pretension_n']:g} N at 30° flexion")
    # above the ranking, and so is how sure it is and its curves against the intact knee
    order = page.evaluate("""() => ['#recommendation-sentence', '#ranking-sureness', '#strain-plot', '#ranking-table']
        .map((s) => document.querySelector(s).getBoundingClientRect().top)""")
    assert order == sorted(order)
    sureness = page.text_content("#ranking-sureness")
    assert f"runner-up's strain error is {second['ranking_error'] - best['ranking_error']:.2f} higher" in sureness
    assert "how sure this ranking is was not measured" in sureness
    assert page.text_content("#curves-of") == "Against the intact knee: the recommendation"

    rows = page.query_selector_all("#ranking-table tbody tr")
    assert [r.get_attribute("data-id") for r in rows] == [c["id"] for c in plan["candidates"][:10]]
    names = {c["id"]: c["name"] for c in plan["candidates"]}
    for row in rows:  # in words; the code stays the row's id
        assert row.query_selector(".candidate-name").text_content() == names[row.get_attribute("data-id")]
    assert not CODE.search(page.inner_text("#step-plan-panel"))
    page.click("#ranking-toggle")
    assert len(page.query_selector_all("#ranking-table tbody tr")) == len(plan["candidates"]) == 12
    assert page.get_attribute("#ranking-toggle", "aria-expanded") == "true"
    page.focus("#ranking-table tbody tr:nth-child(12)")
    page.keyboard.press("Enter")  # a candidate beyond the top ten, chosen by keyboard
    chosen = plan["candidates"][11]
    assert page.text_content("#curves-of") == f"Against the intact knee: rank 12, {chosen['name']}"
    strain = page.evaluate("document.getElementById('strain-plot').data[1].y")
    assert strain == pytest.approx([100 * s for s in chosen["curves"]["strain"]["graft_AM"]])
    page.click("#show-recommended")
    assert page.text_content("#curves-of") == "Against the intact knee: the recommendation"
    page.click("#ranking-toggle")
    assert len(page.query_selector_all("#ranking-table tbody tr")) == 10
    shot(page, "plan")


def axis_titles(page, plot_id):
    return page.evaluate("""(id) => { const plot = document.getElementById(id);
        return [plot.querySelector('.xtitle')?.textContent, plot.querySelector('.ytitle')?.textContent]; }""", plot_id)


def test_every_plot_has_axis_titles_with_units(service, page, planned):
    open_plan(page, service, planned)
    seen = set()
    for step in ("exam", "calibration", "plan"):
        page.click(f"#step-{step}")
        until(page, f"!document.getElementById('step-{step}-panel').hidden")
        if step == "calibration":
            page.wait_for_selector("#fit-plot .xtitle", timeout=30_000)
        plots = page.eval_on_selector_all(f"#step-{step}-panel .js-plotly-plot", "ps => ps.map((p) => p.id)")
        for plot_id in plots:
            assert tuple(axis_titles(page, plot_id)) == AXES[plot_id], plot_id
            seen.add(plot_id)
        shot(page, step)
    assert seen == set(AXES)  # every plot of the page, none left without


def test_the_viewers_strain_plot_reads_flexion_in_degrees(service, page, planned):
    open_plan(page, service, planned)
    page.click("#open-viewer")
    page.wait_for_selector("#viewer-box iframe", timeout=60_000)
    deadline = time.monotonic() + 90
    while not (frames := [f for f in page.frames if f.url.startswith(service.viewer_url)]) or \
            not frames[0].query_selector(".u-legend"):
        assert time.monotonic() < deadline, "the viewer's plot never appeared"
        page.wait_for_timeout(250)
    frame = frames[0]
    labels = frame.eval_on_selector_all(".u-legend .u-series .u-label", "ls => ls.map((l) => l.textContent)")
    assert labels[:3] == ["flexion (°)", "graft AM (%)", "intact aACL (%)"]
    over = frame.query_selector(".u-over")
    over.scroll_into_view_if_needed()
    box = over.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)  # the cursor's values in the legend
    deadline = time.monotonic() + 30
    while (value := frame.eval_on_selector(".u-legend .u-series .u-value", "v => v.textContent")) in ("", "--"):
        assert time.monotonic() < deadline, "the legend never showed the cursor's flexion"
        page.wait_for_timeout(100)
    assert re.fullmatch(r"\d+(\.\d+)?", value), value  # degrees, not "1/1/70 12:00am"
    assert 0 <= float(value) <= 80


def what_if_numbers(page) -> list[float]:
    text = page.text_content("#whatif-numbers")
    return [float(v) for v in text[1:text.index("]")].split(",")]


def rest_what_if(page, client, planned, tibial):
    best = planned["plan"]["candidates"][0]
    tension = {"pretension_n": best["pretension_n"], "fixation_flexion_deg": best["fixation_flexion_deg"]}
    answer = client.post(f"/api/v1/patients/{planned['pid']}/plans/{planned['job']['id']}/what-if",
                         json={"bundles": best["kind"], "tibial_offset_mm": tibial, "graft": best["graft"],
                               "femoral_offset_mm": best["femoral_offset_mm"], "tension": tension})
    assert answer.status_code == 200, answer.text
    return answer.json()


def test_the_tunnel_is_placed_by_typed_coordinates_and_by_the_arrow_keys(service, page, planned):
    open_plan(page, service, planned)
    page.wait_for_selector("#footprint-map #whatif-tunnel", timeout=60_000)
    best = planned["plan"]["candidates"][0]
    assert [float(page.input_value("#whatif-anterior")), float(page.input_value("#whatif-lateral"))] == \
        pytest.approx(best["tibial_offset_mm"])  # the inputs show where the tunnel is
    assert page.text_content("label[for=whatif-anterior]") == "Anterior of the native footprint"
    assert page.text_content("label[for=whatif-lateral]") == "Lateral of the native footprint"

    page.fill("#whatif-anterior", "-2")
    page.fill("#whatif-lateral", "1.5")
    page.press("#whatif-lateral", "Enter")
    until(page, "document.getElementById('whatif-numbers').textContent.startsWith('[-2.0, 1.5]')", timeout_s=60)
    typed = rest_what_if(page, planned["client"], planned, [-2, 1.5])
    assert f"strain error {typed['ranking_error']:.2f}," in page.text_content("#whatif-numbers")
    assert page.get_attribute("#whatif-tunnel", "cx") == "1.5" and page.get_attribute("#whatif-tunnel", "cy") == "2"
    until(page, "document.getElementById('curves-of').textContent.includes('what-if')")
    strain = page.evaluate("document.getElementById('strain-plot').data[1].y")
    assert strain == pytest.approx([100 * s for s in typed["curves"]["strain"]["graft_AM"]])

    page.focus("#footprint-map")  # by the keyboard, with a visible focus
    assert page.evaluate("document.activeElement.id") == "footprint-map"
    assert page.evaluate("getComputedStyle(document.getElementById('footprint-map')).outlineStyle") == "solid"
    page.keyboard.press("ArrowUp")
    page.keyboard.press("ArrowUp")  # 2 x 0.5 mm anterior
    page.keyboard.press("Shift+ArrowRight")  # 2 mm lateral
    until(page, "document.getElementById('whatif-numbers').textContent.startsWith('[-1.0, 3.5]')", timeout_s=60)
    assert what_if_numbers(page) == [-1.0, 3.5]
    assert [page.input_value("#whatif-anterior"), page.input_value("#whatif-lateral")] == ["-1", "3.5"]
    keyed = rest_what_if(page, planned["client"], planned, [-1, 3.5])
    assert f"strain error {keyed['ranking_error']:.2f}," in page.text_content("#whatif-numbers")
    until(page, "!document.getElementById('whatif-add').disabled", timeout_s=60)
    shot(page, "what-if-keyboard")

    page.fill("#whatif-lateral", "")  # a coordinate left out is refused under its field, nothing sent
    page.click("#whatif-try")
    assert page.text_content("#whatif-lateral-error") == "a number of millimetres"
    assert what_if_numbers(page) == [-1.0, 3.5]


def test_the_page_prints_every_step_without_its_controls(service, page, planned):
    open_plan(page, service, planned)
    page.emulate_media(media="print")
    try:
        assert all(page.is_visible(f"#step-{s}-panel") for s in ("exam", "calibration", "plan", "report"))
        assert page.is_visible("#recommendation-sentence") and page.is_visible("#ranking-table")
        # no control but the ranking's headings (sort buttons on the screen, their labels on paper)
        assert not any(b.is_visible() for b in page.query_selector_all("button:not(th > button)"))
        assert page.is_visible("#ranking-table th button")
        assert not page.is_visible("nav.steps") and not page.is_visible("#exam-form")
        assert page.text_content("#ranking-rest") == "2 more candidates are not printed."
        ARTIFACTS.mkdir(exist_ok=True)
        page.pdf(path=str(ARTIFACTS / "plan-page-printed.pdf"))
    finally:
        page.emulate_media(media="screen")
    assert not page.is_visible("#step-exam-panel")
