"""The audit trail of what was refused (in this process): failed and throttled log-ins and
current-password checks, another clinician's objects (answered 404 as if they did not
exist) and an admin's route, each row written in a transaction of its own (the refused
request's rolls back) and kept after the throttle's attempts are pruned.  The viewer links'
refusals are tests/service/test_viewer_access.py's (the viewer's own listener)."""

import time

import httpx
import pytest
from acldss.db.models import AuditEntry, LoginAttempt
from in_process import in_process
from service import INJURED, PATIENT, SMALL_PLAN, patient_of, planned_patient
from sqlalchemy import func, select

WINDOW_S = 5  # ACLDSS_LOGIN_WINDOW_S: the attempts are pruned after it


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    yield from in_process(tmp_path_factory.mktemp("audit-failures"), ACLDSS_LOGIN_WINDOW_S=str(WINDOW_S),
                          ACLDSS_LOGIN_USER_FAILURES="2")


@pytest.fixture(scope="module")
def planned(service):
    """dr-view's planned patient: (dr-view's client, the patient's id, the plan's id)."""
    doctor, pid, plan = planned_patient(service, "dr-view", PATIENT, INJURED, SMALL_PLAN)
    return doctor, pid, plan["id"]


@pytest.fixture(scope="module")
def engine(service):
    engine = service.database()
    yield engine
    engine.dispose()


def refusals(engine, **where) -> list[tuple]:
    """(action, resource, resource_id, patient_id, outcome) of the audit rows matching ``where``, oldest first."""
    with engine.connect() as connection:
        rows = connection.execute(select(AuditEntry).filter_by(**where).order_by(AuditEntry.id)).all()
    return [(r.action, r.resource, r.resource_id, r.patient_id, r.outcome) for r in rows]


def account(admin: httpx.Client, username: str, role: str = "clinician") -> int:
    made = admin.post("/api/v1/users", json={"username": username, "password": "a-long-password", "role": role})
    assert made.status_code == 201, made.text
    return made.json()["id"]


def log_in(service, username: str, password: str = "wrong-password!") -> httpx.Response:
    return service.client().post("/api/v1/auth/token", data={"username": username, "password": password})


def test_failed_and_throttled_log_ins_are_audited_and_outlive_the_attempts(service, admin, engine):
    uid = account(admin, "dr-fail")
    assert [log_in(service, "dr-fail").status_code for _ in range(2)] == [401, 401]
    assert log_in(service, "dr-fail", "a-long-password").status_code == 429  # delayed after 2 failures
    assert log_in(service, "x" * 80).status_code == 401
    assert refusals(engine, user_id=uid, username="dr-fail", address="127.0.0.1") == [
        ("create", "session", None, None, "failed")] * 2 + [("create", "session", None, None, "throttled")]
    assert refusals(engine, user_id=None, username="x" * 64) == [("create", "session", None, None, "failed")]

    def attempts() -> int:
        with engine.connect() as connection:
            return connection.scalar(select(func.count()).where(LoginAttempt.username == "dr-fail"))

    deadline = time.monotonic() + 10 * WINDOW_S
    while attempts() and time.monotonic() < deadline:  # pruned by the next attempts, once out of the window
        log_in(service, "someone-else")
        time.sleep(0.5)
    assert attempts() == 0
    assert len(refusals(engine, user_id=uid, address="127.0.0.1")) == 3  # the audit rows stay


def test_a_wrong_current_password_is_audited(service, admin, engine):
    uid = account(admin, "dr-pw")
    me = service.login("dr-pw")
    wrong = me.post("/api/v1/users/me/password", json={"current_password": "not-my-password",
                                                         "new_password": "another-long-password"})
    assert wrong.status_code == 403
    assert refusals(engine, user_id=uid, outcome="failed") == [("update", "password", str(uid), None, "failed")]


@pytest.mark.slow  # a calibrated, planned patient
def test_another_clinicians_objects_are_not_found_and_audited(service, admin, planned, engine):
    owner, pid, plan_id = planned
    test_id = owner.get(f"/api/v1/patients/{pid}/exam-tests").json()["items"][0]["id"]
    key_id = owner.post("/api/v1/auth/api-keys", json={"name": "theirs"}).json()["id"]
    uid = account(admin, "dr-nosy")
    nosy = service.login("dr-nosy")
    mine = patient_of(nosy, {**PATIENT, "code": "NOSY-1"})["id"]
    tries = [nosy.get(f"/api/v1/patients/{pid}"), nosy.get(f"/api/v1/jobs/{plan_id}"),
             nosy.delete(f"/api/v1/patients/{mine}/exam-tests/{test_id}"),
             nosy.get(f"/api/v1/patients/{mine}/plans/{plan_id}"),  # under a patient of one's own
             nosy.delete(f"/api/v1/auth/api-keys/{key_id}"),
             nosy.get("/api/v1/patients/99999999"), nosy.get(f"/api/v1/jobs/{'0' * 32}")]  # not there: no row
    assert [t.status_code for t in tries] == [404] * 7
    assert nosy.post("/api/v1/users", json={"username": "dr-new", "password": "a-long-password"}).status_code == 403
    assert refusals(engine, user_id=uid, outcome="denied", address="127.0.0.1") == [
        ("read", "patient", str(pid), pid, "denied"), ("read", "job", plan_id, pid, "denied"),
        ("delete", "exam_test", str(test_id), pid, "denied"), ("read", "job", plan_id, pid, "denied"),
        ("delete", "api_key", str(key_id), None, "denied"), ("create", "user", None, None, "denied")]
    assert owner.get(f"/api/v1/patients/{pid}/exam-tests").json()["total"] >= 1  # nothing was done
