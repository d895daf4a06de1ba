"""What-if through the API (in this process): a grid position asked again gives the plan's
own numbers; a position off the grid is scored the same way; bad input names its field;
another clinician's plan stays invisible; one user cannot hold the engine, whose process is
replaced when it dies; the footprint map is the plan's knee; optimise and uncertainty as
jobs; added candidates stay in the ranking.  The websocket for dragging and the event loop
under a large read are tests/service/test_whatif_live.py's."""

import os
import signal
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from acldss.knee.model import compile_model
from acldss.knee.schema import loads_spec
from acldss.planning.conventions import off_plateau, tunnel_pct
from acldss.planning.explore import Position, what_if
from in_process import in_process
from service import clinician_made_by, planned_patient, wait_for

pytestmark = pytest.mark.slow  # a calibrated, planned patient; optimise and uncertainty jobs

PATIENT = {"code": "WHATIF-1", "birth_year": 1990, "sex": "male", "height_m": 1.80, "mass_kg": 80.0,
           "injured_side": "right"}
INJURED = {"device": "KT-1000", "flexion_deg": 25, "knee": "injured", "date": "2026-12-01",
           "points": [{"force_n": 0, "anterior_translation_mm": 0.0}, {"force_n": 30, "anterior_translation_mm": 3.2},
                      {"force_n": 67, "anterior_translation_mm": 6.4}, {"force_n": 89, "anterior_translation_mm": 7.6},
                      {"force_n": 134, "anterior_translation_mm": 9.6}]}
PLAN = {"options": {"bundles": ["single"], "tibial_offsets_mm": [[0, 0], [5, 0]], "tensions": [{"pretension_n": 40}]}}


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    yield from in_process(tmp_path_factory.mktemp("whatif"))


@pytest.fixture(scope="module")
def planned(service):
    doctor, pid, job = planned_patient(service, "dr-what", PATIENT, INJURED, PLAN)
    return doctor, pid, job["id"], doctor.get(job["result_url"]).json()


def test_a_grid_position_asked_again_gives_the_plans_numbers(planned):
    doctor, pid, plan_id, plan = planned
    url = f"/api/v1/patients/{pid}/plans/{plan_id}/what-if"
    for entry in plan["candidates"]:
        answer = doctor.post(url, json={"tibial_offset_mm": entry["tibial_offset_mm"],
                                        "tension": {"pretension_n": 40}}, timeout=120)
        assert answer.status_code == 200, answer.text
        got = answer.json()
        assert got["strain_error"] == pytest.approx(entry["strain_error"], abs=1e-9)
        assert got["lachman"] == pytest.approx(entry["lachman"], abs=1e-9)
        assert got["elapsed_s"] > 0
    # off the grid: what the engine computes on the plan's own knees, in this process
    between = doctor.post(url, json={"tibial_offset_mm": [2.5, 0.0]}, timeout=120).json()
    injured, intact = (compile_model(loads_spec(plan["knees"][k])) for k in ("injured", "intact"))
    here = what_if(injured, intact, [Position(tibial_offset_mm=[2.5, 0.0]).candidate()]).candidates[0]
    assert between["strain_error"] == pytest.approx(here.strain_error, abs=1e-9)
    assert between["id"] == here.id == "sb-t[2.5,0]-p40-bptb"


def test_bad_positions_and_other_clinicians(service, planned):
    doctor, pid, plan_id, _ = planned
    url = f"/api/v1/patients/{pid}/plans/{plan_id}/what-if"
    wrong = doctor.post(url, json={"tibial_offset_mm": [1.0]})
    assert wrong.status_code == 422 and wrong.json()["detail"][0]["loc"][:2] == ["body", "tibial_offset_mm"]
    assert doctor.post(url, json={"tibial_offset_mm": [0, 0], "graft": "steel"}).status_code == 422
    assert doctor.post(f"/api/v1/patients/{pid}/plans/not-a-plan/what-if", json={"tibial_offset_mm": [0, 0]}
                       ).status_code == 404
    other = service.user("dr-other", "clinician")
    assert other.post(url, json={"tibial_offset_mm": [0, 0]}).status_code == 404


def test_positions_off_the_knee_are_refused_naming_the_field(planned):
    """A tunnel 1 km away, or a few mm in front of the plateau, is refused with its field
    (never simulated, never stored); so is a femoral tunnel off the notch wall."""
    doctor, pid, plan_id, plan = planned
    base = f"/api/v1/patients/{pid}/plans/{plan_id}"
    for route in ("what-if", "candidates"):
        far = doctor.post(f"{base}/{route}", json={"tibial_offset_mm": [1e6, -1e6]})
        assert far.status_code == 422 and far.json()["detail"][0]["loc"][:2] == ["body", "tibial_offset_mm"], far.text
        wall = doctor.post(f"{base}/{route}", json={"tibial_offset_mm": [0, 0], "femoral_offset_mm": [0, 0, 6]})
        assert wall.status_code == 422 and "notch wall" in wall.text
        front = doctor.post(f"{base}/{route}", json={"tibial_offset_mm": [9.0, 0.0]}, timeout=120)  # 9 mm: in the disc
        assert front.status_code == 422 and "off the plateau" in front.text, front.text
    assert doctor.get(f"{base}/candidates").json() == []
    sites = {"bundles": ["single"], "tibial_offsets_mm": [[0, 0], [9, 0]], "tensions": [{"pretension_n": 40}]}
    refused = doctor.post(f"/api/v1/patients/{pid}/plans", json={"options": sites})
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == ["body", "options",
                                                                                 "tibial_offsets_mm", 1]
    assert all(off_plateau(loads_spec(plan["knees"]["intact"]), c["tibial_offset_mm"]) is None
               for c in plan["candidates"])


def test_one_user_cannot_hold_the_engine(service, planned):
    """Eight what-ifs at once from one clinician: two are simulated at a time and the others
    are answered 429 at once (a few may arrive after the first two are done)."""
    doctor, pid, plan_id, _ = planned
    url = f"/api/v1/patients/{pid}/plans/{plan_id}/what-if"
    start = threading.Barrier(8)

    def ask(k: int) -> httpx.Response:
        start.wait()
        return doctor.post(url, json={"tibial_offset_mm": [0.1 * k, 0.3]}, timeout=120)

    with ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(ask, range(8)))
    codes = sorted(a.status_code for a in answers)
    assert codes.count(200) >= 1 and codes.count(429) >= 4 and set(codes) <= {200, 429}, codes
    assert all(a.headers.get("Retry-After") for a in answers if a.status_code == 429)


def test_the_footprint_map_is_the_plans_knee(planned):
    doctor, pid, plan_id, plan = planned
    drawn = doctor.get(f"/api/v1/patients/{pid}/plans/{plan_id}/footprint-map").json()
    intact = loads_spec(plan["knees"]["intact"])
    acl = {b.name: b.tibia_mm for b in intact.ligaments}
    assert drawn["native_mm"]["aACL"] == [0.0, 0.0]
    assert drawn["native_mm"]["pACL"] == pytest.approx([acl["pACL"][0] - acl["aACL"][0],
                                                        acl["pACL"][2] - acl["aACL"][2]], abs=0.01)  # a right knee
    assert {c["name"] for c in drawn["compartments"]} == {"medial", "lateral"}
    medial = next(c for c in drawn["compartments"] if c["name"] == "medial")
    assert medial["center_mm"][1] < 0  # medial of the footprint
    box = drawn["on_plateau_mm"]  # its corners put the tunnel on the plateau's margins
    for anterior in box["anterior"]:
        assert off_plateau(intact, [anterior * 0.999, 0.0]) is None
        assert off_plateau(intact, [anterior * 1.02 + 0.05 * (1 if anterior > 0 else -1), 0.0]) is not None


def test_optimise_as_a_job_beats_the_grid_and_gives_its_region_in_both_conventions(planned):
    doctor, pid, plan_id, plan = planned
    started = doctor.post(f"/api/v1/patients/{pid}/plans/{plan_id}/optimise",
                          json={"bundles": "single", "graft": "bptb", "tension": {"pretension_n": 40}})
    assert started.status_code == 202
    job = wait_for(doctor, started.json()["status_url"], timeout_s=600)
    assert job["status"] == "succeeded", job
    found = doctor.get(job["result_url"]).json()
    assert found["best"]["ranking_error"] <= found["grid_best_error"] + 1e-9  # never worse than the octagon's best
    assert found["evaluations"] > 9 and len(found["region_tibial_mm"]) == 12
    intact = loads_spec(plan["knees"]["intact"])
    assert found["region_tibial_pct"] == [tunnel_pct(intact, p) for p in found["region_tibial_mm"]]
    assert found["best"]["tibial_position_pct"] == tunnel_pct(intact, found["best"]["tibial_offset_mm"])


def test_an_optimise_job_can_be_cancelled(planned):
    doctor, pid, plan_id, _ = planned
    url = doctor.post(f"/api/v1/patients/{pid}/plans/{plan_id}/optimise", json={}).json()["status_url"]
    wait_for(doctor, url, until=("running",))
    assert doctor.post(f"{url}/cancel").status_code == 200
    job = wait_for(doctor, url)
    assert job["status"] == "cancelled", job


def test_a_plan_under_uncertainty_through_the_api(planned):
    doctor, pid, _, _ = planned
    started = doctor.post(f"/api/v1/patients/{pid}/plans", json={**PLAN, "uncertainty": 3})
    assert started.status_code == 202, started.text
    job = wait_for(doctor, started.json()["status_url"])
    assert job["status"] == "succeeded", job
    result = doctor.get(job["result_url"]).json()
    assert result["uncertainty"]["samples"] == 3 and result["uncertainty"]["summary"]
    assert sum(c["p_best"] for c in result["candidates"]) == pytest.approx(1.0)
    assert all(1 <= c["rank_interval"][0] <= c["rank_interval"][1] <= 2 for c in result["candidates"])
    twenty_tensions = {"tensions": [{"pretension_n": t} for t in range(10, 210, 10)]}  # 9 x 2 x 20 = 360 candidates
    too_much = doctor.post(f"/api/v1/patients/{pid}/plans", json={"options": twenty_tensions, "uncertainty": 64})
    assert too_much.status_code == 422 and "65 plans x 360 candidates" in too_much.text


def _engine_processes(root: int) -> list[int]:
    """The API's engine process(es): descendants of ``root`` started from a fork server
    by another fork-server process (/proc, as no process library is installed)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))

    def cmdline(pid: int) -> str:
        try:
            return (Path("/proc") / str(pid) / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            return ""

    found, stack = [], [root]
    while stack:
        pid = stack.pop()
        for child in children.get(pid, []):
            if "forkserver" in cmdline(child) and "forkserver" in cmdline(pid):
                found.append(child)
            stack.append(child)
    return found


def test_a_dead_engine_process_is_replaced(service, planned):
    doctor, pid, plan_id, _ = planned
    url = f"/api/v1/patients/{pid}/plans/{plan_id}/what-if"
    assert doctor.post(url, json={"tibial_offset_mm": [1.0, 0.0]}, timeout=120).status_code == 200
    engines = _engine_processes(os.getpid())  # the API is this process
    assert engines, "no engine process found under the API's process"
    for engine in engines:
        os.kill(engine, signal.SIGKILL)
    again = doctor.post(url, json={"tibial_offset_mm": [1.0, 0.0]}, timeout=120)
    assert again.status_code == 200, again.text


def test_an_added_candidate_stays_in_the_plans_ranking(service, planned):
    """Added once, kept: listed for the plan's owner in a new session, placed where the plan's
    own criterion puts it, the same position twice one candidate, removable; another
    clinician sees nothing."""
    doctor, pid, plan_id, plan = planned
    url = f"/api/v1/patients/{pid}/plans/{plan_id}/candidates"
    grid = plan["candidates"][-1]  # a grid position added again is the plan's own candidate
    first = doctor.post(url, json={"tibial_offset_mm": grid["tibial_offset_mm"], "tension": {"pretension_n": 40}},
                        timeout=120)
    assert first.status_code == 201, first.text
    placed = first.json()
    assert placed["ranking_error_in_plan"] == pytest.approx(grid["ranking_error"], abs=1e-9)
    assert placed["rank_in_plan"] == grid["rank"] + 1  # ties rank after the plan's own
    off_grid = doctor.post(url, json={"tibial_offset_mm": [2.5, 0.0]}, timeout=120).json()
    errors_in_plan = sorted(c["ranking_error"] for c in plan["candidates"])
    assert off_grid["rank_in_plan"] == 1 + sum(e <= off_grid["ranking_error_in_plan"] for e in errors_in_plan)
    again = doctor.post(url, json={"tibial_offset_mm": [2.5, 0.0]}, timeout=120)
    assert again.status_code == 200 and again.json()["candidate"] == off_grid["candidate"]

    fresh = service.login("dr-what")
    listed = fresh.get(url).json()
    assert [p["candidate"]["id"] for p in listed] == [placed["candidate"]["id"], off_grid["candidate"]["id"]]
    other = clinician_made_by(service.user("cand-admin", "admin"), service, "dr-other-cand")
    assert other.get(url).status_code == 404
    assert other.post(url, json={"tibial_offset_mm": [0, 0]}).status_code == 404
    assert fresh.delete(f"{url}/{off_grid['candidate']['id']}").status_code == 204
    assert [p["candidate"]["id"] for p in fresh.get(url).json()] == [placed["candidate"]["id"]]
    assert fresh.delete(f"{url}/{off_grid['candidate']['id']}").status_code == 404
    bad = fresh.post(url, json={"tibial_offset_mm": [1.0]})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][:2] == ["body", "tibial_offset_mm"]
