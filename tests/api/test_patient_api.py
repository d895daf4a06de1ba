"""The API's patients, jobs, keys and refusals (in this process), on SQLite and PostgreSQL:
an Idempotency-Key's replay, other clinicians' patients invisible, 422s naming the field,
jobs that cannot start, a running calibration cancelled, search and paging with their audit
rows, an API key as a log-in, and OpenAPI's response schemas.  The whole flow over HTTP and
the report batch over the queue are tests/service/test_api.py's."""

import pytest
from acldss.db.models import AuditEntry
from in_process import in_process
from service import INJURED, PATIENT, patient_of, wait_for
from sqlalchemy import func, select


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def service(request, tmp_path_factory):
    yield from in_process(tmp_path_factory.mktemp(request.param), request.param)


def test_openapi_documents_every_response(service):
    """Every operation's success response has a schema: a model, or a file's media type."""
    spec = service.client().get("/openapi.json").json()
    undocumented = []
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            success = {code: r for code, r in operation["responses"].items() if code.startswith("2")}
            if any(code != "204" and not any(m.get("schema") for m in r.get("content", {}).values())
                   for code, r in success.items()):
                undocumented.append(f"{method.upper()} {path}")
    assert not undocumented
    plan = spec["paths"]["/api/v1/patients/{patient_id}/plans/{job_id}"]["get"]["responses"]["200"]
    assert plan["content"]["application/json"]["schema"]["$ref"].endswith("/PlanResult")
    assert "CandidateResult" in spec["components"]["schemas"]


def test_idempotency_key_returns_the_same_job(clinician, patient):
    pid = patient["id"]
    assert clinician.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED).status_code == 201  # calibratable
    first = clinician.post(f"/api/v1/patients/{pid}/simulations", headers={"Idempotency-Key": "sim-1"},
                           json={"model": "generic", "forces_n": [0, 89]})
    second = clinician.post(f"/api/v1/patients/{pid}/simulations", headers={"Idempotency-Key": "sim-1"},
                            json={"model": "generic", "forces_n": [0, 89]})
    assert first.status_code == second.status_code == 202
    assert first.json()["job_id"] == second.json()["job_id"]
    job = wait_for(clinician, first.json()["status_url"])
    result = clinician.get(job["result_url"]).json()
    assert result["points"][1]["anterior_translation_mm"] > 2.0
    # the key names that request: another body, or another route, is refused (never the first job)
    other_body = clinician.post(f"/api/v1/patients/{pid}/simulations", headers={"Idempotency-Key": "sim-1"},
                                json={"model": "generic", "forces_n": [0, 134]})
    other_route = clinician.post(f"/api/v1/patients/{pid}/calibrations", headers={"Idempotency-Key": "sim-1"},
                                 json={"starts": 2})
    for refused in (other_body, other_route):
        assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == ["header", "Idempotency-Key"]


def test_other_clinicians_patients_stay_invisible(service, admin, clinician, patient):
    admin.post("/api/v1/users", json={"username": "dr-b", "password": "a-long-password", "role": "clinician"})
    other = service.login("dr-b")
    pid = patient["id"]
    for method, path in (("get", f"/api/v1/patients/{pid}"), ("get", f"/api/v1/patients/{pid}/lachman-tests"),
                         ("put", f"/api/v1/patients/{pid}/mri"), ("delete", f"/api/v1/patients/{pid}"),
                         ("post", f"/api/v1/patients/{pid}/calibrations"),
                         ("post", f"/api/v1/patients/{pid}/plans/any/viewer")):
        response = getattr(other, method)(path, **({"json": {}} if method in ("put", "post") else {}))
        assert response.status_code == 404, (path, response.text)
    assert other.get("/api/v1/patients").json()["total"] == 0
    assert admin.get(f"/api/v1/patients/{pid}").status_code == 200  # admins see all
    assert other.post("/api/v1/users", json={"username": "x-y-z", "password": "a-long-password"}).status_code == 403
    assert service.client().get("/api/v1/patients").status_code == 401
    assert service.client({"Authorization": "Bearer nope"}).get("/api/v1/patients").status_code == 401


@pytest.mark.parametrize(("path", "body", "field"), [
    ("patients", {**PATIENT, "height_m": 17.5}, "height_m"),
    ("patients", {**PATIENT, "sex": "x"}, "sex"),
    ("patients", {**PATIENT, "code": "Jane Doe"}, "code"),
    ("patients", {k: v for k, v in PATIENT.items() if k != "mass_kg"}, "mass_kg"),
    ("patients", {**PATIENT, "injured_side": "both"}, "injured_side"),
    ("lachman-tests", {**INJURED, "flexion_deg": 130}, "flexion_deg"),
    ("lachman-tests", {**INJURED, "points": INJURED["points"][:2]}, "points"),
    ("lachman-tests", {**INJURED, "points": [INJURED["points"][0], {"force_n": 30, "anterior_translation_mm": 45},
                                             INJURED["points"][2]]}, "anterior_translation_mm"),
    ("lachman-tests", {**INJURED, "points": [INJURED["points"][0], INJURED["points"][2], INJURED["points"][1]]},
     "points"),
    ("lachman-tests", {**INJURED, "points": [INJURED["points"][0], {"force_n": "NaN", "anterior_translation_mm": 3},
                                             INJURED["points"][2]]}, "force_n"),
    ("lachman-tests", {**INJURED, "device": "tape"}, "device"),
    ("mri", {"acl_length_mm": 3.8}, "acl_length_mm"),
    ("plans", {"options": {"grafts": ["custom"]}}, "custom_stiffness_n_per_mm"),
    ("calibrations", {"starts": 0}, "starts"),
])
def test_invalid_input_gets_422_with_the_field(clinician, patient, path, body, field):
    url = "/api/v1/patients" if path == "patients" else f"/api/v1/patients/{patient['id']}/{path}"
    method = clinician.put if path == "mri" else clinician.post
    response = method(url, json=body)
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert any(field in ".".join(map(str, d["loc"])) or field in d["msg"] for d in detail), detail


def test_jobs_that_cannot_start_say_why(clinician, patient):
    fresh = clinician.post("/api/v1/patients", json={**PATIENT, "code": "KNEE-018"}).json()
    response = clinician.post(f"/api/v1/patients/{fresh['id']}/calibrations", json={})
    assert response.status_code == 422 and "Lachman" in response.json()["detail"][0]["msg"]
    response = clinician.post(f"/api/v1/patients/{fresh['id']}/plans", json={})
    assert response.status_code == 422 and "calibrate" in response.json()["detail"][0]["msg"]
    assert clinician.get("/api/v1/patients?limit=0").status_code == 422
    assert clinician.get("/api/v1/jobs?status=done").status_code == 422
    assert clinician.post("/api/v1/patients", json=PATIENT).status_code == 409  # the code is taken


def test_cancelling_a_running_calibration(clinician):
    pid = patient_of(clinician, {**PATIENT, "code": "KNEE-CANCEL"})["id"]
    assert clinician.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED).status_code == 201
    started = clinician.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 16})
    wait_for(clinician, started.json()["status_url"], until=("running",))
    clinician.post(f"{started.json()['status_url']}/cancel")
    job = wait_for(clinician, started.json()["status_url"])
    assert job["status"] == "cancelled" and job["result_url"] is None


def test_search_paging_and_audit(service, clinician, patient):
    assert clinician.put(f"/api/v1/patients/{patient['id']}/mri", json={"pcl_length_mm": 35.0}).status_code == 200
    page = clinician.get("/api/v1/patients", params={"code": "KNEE-01", "limit": 1}).json()
    assert page["total"] >= 1 and len(page["items"]) == 1 and page["limit"] == 1
    clinician.get(f"/api/v1/patients/{patient['id']}")
    engine = service.database()
    with engine.connect() as connection:
        reads = connection.scalar(select(func.count()).select_from(AuditEntry).where(
            AuditEntry.patient_id == patient["id"], AuditEntry.action == "read"))
        actions = set(connection.scalars(select(AuditEntry.action).where(AuditEntry.patient_id == patient["id"])))
    engine.dispose()
    assert reads >= 3 and {"create", "read", "update"} <= actions


def test_an_api_key_works_like_a_login(service, clinician):
    made = clinician.post("/api/v1/auth/api-keys", json={"name": "batch script"})
    assert made.status_code == 201
    key = made.json()["access_token"]
    me = service.client({"Authorization": f"Bearer {key}"}).get("/api/v1/users/me")
    assert me.status_code == 200 and me.json()["username"] == "dr-a"
    wrong = service.client().post("/api/v1/auth/token", data={"username": "dr-a", "password": "wrong-password"})
    assert wrong.status_code == 401
