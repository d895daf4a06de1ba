"""Every route of the API writes its audit row, in the request's transaction, before the
answer: a walk over all of OpenAPI's operations (in this process), each called as a
clinician or admin would, the audit table read after each answer.  A new route without
an entry here fails the walk."""

import time

import pytest
from acldss.db.models import AuditEntry
from in_process import in_process
from service import INJURED, PATIENT, SMALL_PLAN, wait_for
from sqlalchemy import func, select

pytestmark = pytest.mark.slow  # a calibration, plans and a report batch on the walk


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    yield from in_process(tmp_path_factory.mktemp("audit"))


class Walk:
    """Calls routes and checks that each answer was preceded by a new audit row."""

    def __init__(self, service):
        self.engine = service.database()
        self.walked: set[tuple[str, str]] = set()

    def rows(self) -> int:
        with self.engine.connect() as connection:
            return connection.scalar(select(func.count()).select_from(AuditEntry))

    def last(self) -> AuditEntry:
        with self.engine.connect() as connection:
            return connection.execute(select(AuditEntry).order_by(AuditEntry.id.desc()).limit(1)).first()

    def call(self, client, method: str, template: str, url: str | None = None, expect: int = 200, **kwargs):
        before = self.rows()
        answer = client.request(method, url or template, **kwargs)
        assert answer.status_code == expect, (template, answer.text)
        assert self.rows() > before, f"{method} {template} wrote no audit row"
        self.walked.add((method, template))
        return answer


def test_every_route_writes_its_audit_row(service):
    admin = service.user("audit-admin", "admin")
    doctor = service.user("audit-dr", "clinician")
    spec = doctor.get("/openapi.json").json()
    # every API route (the health probes carry neither a user nor data)
    operations = {(method.upper(), path) for path, item in spec["paths"].items() for method in item
                  if path.startswith("/api/")}
    walk = Walk(service)
    p = "/api/v1/patients/{patient_id}"

    pid = walk.call(doctor, "POST", "/api/v1/patients", expect=201, json=PATIENT).json()["id"]
    at = f"/api/v1/patients/{pid}"
    walk.call(doctor, "GET", "/api/v1/patients")
    walk.call(doctor, "GET", p, at)
    walk.call(doctor, "PUT", p, at, json={**PATIENT, "mass_kg": 62.0})
    walk.call(doctor, "POST", p + "/lachman-tests", at + "/lachman-tests", expect=201, json=INJURED)
    walk.call(doctor, "GET", p + "/lachman-tests", at + "/lachman-tests")
    valgus = {"kind": "valgus_stress", "knee": "injured", "points": [{"moment_nm": 0, "rotation_deg": 0},
                                                                     {"moment_nm": 10, "rotation_deg": 9.0}]}
    test_id = walk.call(doctor, "POST", p + "/exam-tests", at + "/exam-tests", expect=201, json=valgus).json()["id"]
    walk.call(doctor, "GET", p + "/exam-tests", at + "/exam-tests")
    walk.call(doctor, "DELETE", p + "/exam-tests/{test_id}", f"{at}/exam-tests/{test_id}", expect=204)
    walk.call(doctor, "PUT", p + "/mri", at + "/mri", json={"acl_length_mm": 33.0})
    walk.call(doctor, "GET", p + "/mri", at + "/mri")
    started = walk.call(doctor, "POST", p + "/calibrations", at + "/calibrations", expect=202, json={"starts": 2})
    calibration = wait_for(doctor, started.json()["status_url"])
    assert calibration["status"] == "succeeded"
    replayed = {"Idempotency-Key": "audit-walk-plan"}
    started = walk.call(doctor, "POST", p + "/plans", at + "/plans", expect=202, json=SMALL_PLAN, headers=replayed)
    plan = wait_for(doctor, started.json()["status_url"])
    assert plan["status"] == "succeeded"
    walk.call(doctor, "POST", p + "/plans", at + "/plans", expect=202, json=SMALL_PLAN, headers=replayed)
    assert walk.last().action == "read"  # a replay creates nothing: no false "create" row
    walk.call(doctor, "GET", p + "/calibrations", at + "/calibrations")
    walk.call(doctor, "GET", p + "/calibrations/{job_id}", f"{at}/calibrations/{calibration['id']}")
    walk.call(doctor, "GET", p + "/plans", at + "/plans")
    walk.call(doctor, "GET", p + "/plans/{job_id}", f"{at}/plans/{plan['id']}")
    walk.call(doctor, "GET", p + "/plans/{job_id}/footprint-map", f"{at}/plans/{plan['id']}/footprint-map")
    optimising = walk.call(doctor, "POST", p + "/plans/{job_id}/optimise", f"{at}/plans/{plan['id']}/optimise",
                           expect=202, json={})
    doctor.post(f"/api/v1/jobs/{optimising.json()['job_id']}/cancel")  # its work is not what this walk is about
    walk.call(doctor, "POST", p + "/plans/{job_id}/what-if", f"{at}/plans/{plan['id']}/what-if",
              json={"tibial_offset_mm": [0, 0]})
    added = walk.call(doctor, "POST", p + "/plans/{job_id}/candidates", f"{at}/plans/{plan['id']}/candidates",
                      expect=201, json={"tibial_offset_mm": [1, 0]}).json()["candidate"]["id"]
    assert walk.last().action == "create"
    walk.call(doctor, "GET", p + "/plans/{job_id}/candidates", f"{at}/plans/{plan['id']}/candidates")
    walk.call(doctor, "DELETE", p + "/plans/{job_id}/candidates/{candidate_id}",
              f"{at}/plans/{plan['id']}/candidates/{added}", expect=204)
    assert walk.last().action == "delete"
    walk.call(doctor, "POST", p + "/plans/{job_id}/viewer", f"{at}/plans/{plan['id']}/viewer", expect=201)
    walk.call(doctor, "GET", p + "/report.{fmt}", f"{at}/report.pdf")
    started = walk.call(doctor, "POST", p + "/simulations", at + "/simulations", expect=202,
                        json={"model": "generic", "forces_n": [0, 89]})
    simulation = wait_for(doctor, started.json()["status_url"])
    walk.call(doctor, "GET", "/api/v1/jobs")
    walk.call(doctor, "GET", "/api/v1/jobs/{job_id}", f"/api/v1/jobs/{simulation['id']}")
    walk.call(doctor, "GET", "/api/v1/jobs/{job_id}/result", f"/api/v1/jobs/{simulation['id']}/result")
    walk.call(doctor, "POST", "/api/v1/jobs/{job_id}/cancel", f"/api/v1/jobs/{simulation['id']}/cancel")
    models = walk.call(doctor, "GET", "/api/v1/models").json()["items"]
    mine = next(m for m in models if m["patient_id"] == pid)
    walk.call(doctor, "GET", "/api/v1/models/{content_hash}", f"/api/v1/models/{mine['content_hash']}")

    record = {**PATIENT, "code": "AUDIT-B1", "lachman_tests": [INJURED]}
    batch = walk.call(doctor, "POST", "/api/v1/reports/batch", expect=202,
                      json={"patients": [record], "starts": 2, "options": SMALL_PLAN["options"]}).json()
    b = "/api/v1/reports/batch/{batch_id}"
    deadline = time.monotonic() + 240
    while not (listing := doctor.get(batch["status_url"]).json())["done"] and time.monotonic() < deadline:
        time.sleep(0.5)
    walk.call(doctor, "GET", b, batch["status_url"])
    walk.call(doctor, "GET", b + "/summary.csv", listing["summary_csv_url"])
    walk.call(doctor, "GET", b + "/{job_id}.{fmt}", listing["rows"][0]["pdf_url"])

    key = walk.call(doctor, "POST", "/api/v1/auth/api-keys", expect=201, json={"name": "audit"}).json()
    walk.call(doctor, "GET", "/api/v1/auth/api-keys")
    walk.call(doctor, "DELETE", "/api/v1/auth/api-keys/{key_id}", f"/api/v1/auth/api-keys/{key['id']}", expect=204)
    walk.call(doctor, "GET", "/api/v1/users/me")
    made = walk.call(admin, "POST", "/api/v1/users", expect=201,
                     json={"username": "audit-new", "password": "another-long-password", "role": "clinician"}).json()
    walk.call(admin, "PATCH", "/api/v1/users/{user_id}", f"/api/v1/users/{made['id']}", json={"disabled": True})
    walk.call(admin, "GET", "/api/v1/users")
    walk.call(admin, "GET", "/api/v1/audit", params={"patient_id": pid})
    walk.call(admin, "GET", "/api/v1/audit.csv", params={"action": "delete"})
    forced = walk.call(admin, "POST", "/api/v1/users", expect=201, json={
        "username": "audit-forced", "password": "another-long-password", "must_change_password": True}).json()
    walk.call(doctor, "POST", "/api/v1/auth/password-change", json={
        "username": forced["username"], "current_password": "another-long-password",
        "new_password": "a-newer-long-password"})
    walk.call(doctor, "POST", "/api/v1/users/me/password", expect=204,
              json={"current_password": "a-long-password", "new_password": "a-newer-long-password"})
    walk.call(doctor, "POST", "/api/v1/auth/token", data={"username": "audit-dr", "password": "a-newer-long-password"})
    walk.call(doctor, "DELETE", p, at, expect=204)
    walk.call(doctor, "POST", "/api/v1/auth/logout", expect=204)

    assert operations - walk.walked == set(), "routes the walk does not cover"
