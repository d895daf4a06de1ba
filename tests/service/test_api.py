"""The service over HTTP: a started server with a worker, on SQLite and on PostgreSQL with
Redis: the whole flow from a patient to the plan's report and viewer, a revocation seen by
every API process, a report batch over the queue.  What the API answers is tested in
process (tests/api/test_patient_api.py, test_hardening.py)."""

import tomllib

import pytest
from acldss.calibration import CalibrationSummary
from acldss.planning.result import PlanResult
from service import (
    HEALTHY,
    INJURED,
    PATIENT,
    SMALL_PLAN,
    wait_for,
)


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def service(request, start_service):
    return start_service(request.param, request.param)


def test_whole_flow_from_patient_to_plan(service, clinician, patient):
    pid = patient["id"]
    assert clinician.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED).status_code == 201
    assert clinician.post(f"/api/v1/patients/{pid}/lachman-tests", json=HEALTHY).status_code == 201
    assert clinician.put(f"/api/v1/patients/{pid}/mri", json={"pcl_length_mm": 35.0}).status_code == 200
    tests = clinician.get(f"/api/v1/patients/{pid}/lachman-tests").json()
    assert tests["total"] == 2 and tests["items"][0]["points"][1]["anterior_translation_mm"] == 3.4

    # four starts: with two, both end on the pPCL's search bound for this patient (a local
    # optimum at 0.22 mm RMS, refused as on a bound); four find the fit (0.12 mm)
    started = clinician.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 4})
    assert started.status_code == 202 and started.headers["location"] == started.json()["status_url"]
    job = wait_for(clinician, started.json()["status_url"])
    assert job["status"] == "succeeded", job
    assert set(job) >= {"id", "kind", "status", "progress", "message", "queue_position", "attempts", "error",
                        "result_url"}
    calibration = clinician.get(job["result_url"]).json()
    CalibrationSummary.model_validate(calibration)  # what the OpenAPI says it is
    assert calibration["rms_mm"] < 1.0 and "aPCL" in calibration["parameters"]
    assert isinstance(calibration["unidentifiable"], list) and calibration["intact_twin"]["rms_mm"] < 1.0

    models = clinician.get("/api/v1/models").json()["items"]
    kinds = {m["kind"] for m in models}
    assert {"generic", "calibrated", "intact_twin"} <= kinds
    calibrated = next(m for m in models if m["kind"] == "calibrated")
    spec = tomllib.loads(clinician.get(calibrated["url"]).text)
    assert spec["side"] == "left" and spec["provenance"]["rms_mm"] == pytest.approx(calibration["rms_mm"])

    planned = clinician.post(f"/api/v1/patients/{pid}/plans", json=SMALL_PLAN)
    assert planned.status_code == 202
    job = wait_for(clinician, planned.json()["status_url"])
    assert job["status"] == "succeeded", job
    result = clinician.get(job["result_url"]).json()
    assert PlanResult.model_validate(result).models["injured"] == calibrated["content_hash"]
    assert [c["rank"] for c in result["candidates"]] == [1, 2, 3, 4]
    assert len(result["candidates"][0]["curves"]["strain"]["graft_AM"]) == 91
    assert clinician.get(f"/api/v1/patients/{pid}/plans").json()["total"] == 1
    check_viewer(service, clinician, pid, job["id"])
    pdf = clinician.get(f"/api/v1/patients/{pid}/report.pdf")
    assert pdf.status_code == 200 and pdf.headers["content-type"] == "application/pdf"
    from io import BytesIO

    from pypdf import PdfReader

    text = "".join(page.extract_text() for page in PdfReader(BytesIO(pdf.content)).pages)
    assert PATIENT["code"] in text and result["candidates"][0]["id"] in text


def fresh(service, token: str, path: str = "/api/v1/users/me", times: int = 8) -> set[int]:
    """The status codes of ``times`` requests with ``token``, each on a new connection, which
    the API processes share: a per-process cache of credentials would answer differently."""
    import httpx

    return {httpx.get(f"{service.url}{path}", headers={"Authorization": f"Bearer {token}"}).status_code
            for _ in range(times)}


def test_a_revocation_holds_in_every_api_process_at_once(service, admin):
    """A log-out, a deleted API key, a new password and a disabled user, each seen by every
    API process (two here) at once: credentials are read from the database on every request."""
    admin.post("/api/v1/users", json={"username": "dr-revoke", "password": "a-long-password", "role": "clinician"})
    ended, other = service.login("dr-revoke"), service.login("dr-revoke")
    key = ended.post("/api/v1/auth/api-keys", json={"name": "k"}).json()
    tokens = {name: client.headers["Authorization"].split()[1] for name, client in (("ended", ended), ("other", other))}
    assert all(fresh(service, token) == {200} for token in (*tokens.values(), key["access_token"]))  # each process knows them
    assert ended.post("/api/v1/auth/logout").status_code == 204
    assert fresh(service, tokens["ended"]) == {401} and fresh(service, tokens["other"]) == {200}
    assert other.delete(f"/api/v1/auth/api-keys/{key['id']}").status_code == 204
    assert fresh(service, key["access_token"]) == {401}
    newer = service.login("dr-revoke")
    assert other.post("/api/v1/users/me/password", json={"current_password": "a-long-password",
                                                          "new_password": "another-long-password"}).status_code == 204
    assert fresh(service, newer.headers["Authorization"].split()[1]) == {401} and fresh(service, tokens["other"]) == {200}
    uid = other.get("/api/v1/users/me").json()["id"]
    assert admin.patch(f"/api/v1/users/{uid}", json={"disabled": True}).status_code == 200
    assert fresh(service, tokens["other"]) == {401}


def check_viewer(service, clinician, pid, plan_job):
    """The plan's 3D viewer through the API: a short-lived link, the page, the scene over
    the proxied websocket; the link is no bearer token, and a wrong one opens nothing."""
    import httpx
    from viser_client import ViserClient

    opened = clinician.post(f"/api/v1/patients/{pid}/plans/{plan_job}/viewer")
    assert opened.status_code == 201, opened.text
    url = opened.json()["url"]
    assert url.startswith(f"{service.viewer_url}/viewer/")  # the viewer's own origin
    page = httpx.get(url, timeout=60)
    assert page.status_code == 200 and "<html" in page.text[:200].lower()
    client = ViserClient(url=url.replace("http://", "ws://").rstrip("/"))
    try:
        messages = client.receive()
    finally:
        client.close()
    assert {"/femur", "/tibia/bone"} <= {m["name"] for m in messages if m["type"] == "MeshMessage"}
    assert any(m["type"] == "LineSegmentsMessage" and m["name"] == "/ligaments/graft_AM" for m in messages)
    token = url.split("/")[4]
    assert httpx.get(f"{service.url}/api/v1/users/me", headers={"Authorization": f"Bearer {token}"}).status_code == 401
    assert httpx.get(f"{service.viewer_url}/viewer/v_not-a-token/").status_code == 404


def test_a_report_batch_spreads_over_the_queue(clinician):
    good = {**{k: v for k, v in PATIENT.items()}, "lachman_tests": [INJURED]}
    invalid = [{**good, "code": "B-1"}, {**good, "code": "B-2", "height_m": 0.2}]
    refused = clinician.post("/api/v1/reports/batch", json={"patients": invalid})
    assert refused.status_code == 422  # validated like one patient, before any job
    assert refused.json()["detail"][0]["loc"] == ["body", "patients", 1, "height_m"]
    torn = {**INJURED, "points": [{"force_n": f, "anterior_translation_mm": x}
                                  for f, x in ((0, 0.0), (30, 38.0), (67, 39.0), (134, 40.0))]}
    patients = [{**good, "code": "B-1"}, {**good, "code": "B-2", "lachman_tests": [torn]}, {**good, "code": "B-3"}]
    started = clinician.post("/api/v1/reports/batch", json={"patients": patients, "starts": 2,
                                                            "options": SMALL_PLAN["options"]})
    assert started.status_code == 202
    url = started.json()["status_url"]
    import time

    deadline = time.monotonic() + 240
    while not (batch := clinician.get(url).json())["done"] and time.monotonic() < deadline:
        time.sleep(0.5)
    assert batch["done"]
    rows = {r["code"]: r for r in batch["rows"]}
    assert rows["B-1"]["status"] == rows["B-3"]["status"] == "ok"
    assert rows["B-2"]["status"] == "error" and "laxity" in rows["B-2"]["error"]  # the knee cannot be fitted
    assert clinician.get(rows["B-1"]["pdf_url"]).content[:4] == b"%PDF"
    summary = clinician.get(batch["summary_csv_url"]).text.splitlines()
    assert summary[0].startswith("code,recommended_candidate") and len(summary) == 4
