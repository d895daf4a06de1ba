"""The audit trail of what was refused, over HTTP on a started server: failed and throttled
log-ins and current-password checks, another clinician's objects (answered 404 as if they
did not exist), an admin's route, and every use of a viewer link, each row written in a
transaction of its own (the refused request's rolls back) and kept after the throttle's
attempts are pruned; and viewer links that end with the log-in that made them, a new
password or their user's disabling."""

import time

import httpx
import pytest
import viser
import websockets.sync.client
from acldss.db.models import AuditEntry, LoginAttempt
from service import INJURED, PATIENT, SMALL_PLAN, patient_of, planned_patient
from sqlalchemy import create_engine, func, select
from websockets.exceptions import ConnectionClosed

WINDOW_S = 5  # ACLDSS_LOGIN_WINDOW_S: the attempts are pruned after it


@pytest.fixture(scope="module")
def service(start_service):
    return start_service("audit-failures", ACLDSS_LOGIN_WINDOW_S=str(WINDOW_S), ACLDSS_LOGIN_USER_FAILURES="2")


@pytest.fixture(scope="module")
def planned(service):
    """dr-view's planned patient: (dr-view's client, the patient's id, the plan's id)."""
    doctor, pid, plan = planned_patient(service, "dr-view", PATIENT, INJURED, SMALL_PLAN)
    return doctor, pid, plan["id"]


@pytest.fixture(scope="module")
def engine(service):
    engine = create_engine(f"sqlite:///{service.env['ACLDSS_DATA_DIR']}/acldss.db")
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
    return httpx.post(f"{service.url}/api/v1/auth/token", data={"username": username, "password": password})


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


def link(client: httpx.Client, pid: int, plan_id: str) -> str:
    opened = client.post(f"/api/v1/patients/{pid}/plans/{plan_id}/viewer")
    assert opened.status_code == 201, opened.text
    return opened.json()["url"].rstrip("/")


def page(url: str) -> int:
    return httpx.get(f"{url}/", timeout=60).status_code


def test_a_viewer_link_ends_with_the_log_in_that_made_it(service, planned, engine):
    _, pid, plan_id = planned
    ending, staying = service.login("dr-view"), service.login("dr-view")
    ended, kept = link(ending, pid, plan_id), link(staying, pid, plan_id)
    assert page(ended) == 200 and page(kept) == 200
    socket = websockets.sync.client.connect(ended.replace("http://", "ws://"), max_size=None,
                                            subprotocols=[f"viser-v{viser.__version__}"])
    socket.recv(timeout=30)  # the scene begins to arrive
    assert ending.post("/api/v1/auth/logout").status_code == 204
    assert page(ended) == 404 and page(kept) == 200
    with pytest.raises(ConnectionClosed) as closed:  # the open socket too, within the viewer's recheck
        while True:
            socket.recv(timeout=30)
    assert closed.value.rcvd.code == 4401
    uses = refusals(engine, resource="plan_viewer", address="127.0.0.1")
    assert ("read", "plan_viewer", plan_id, pid, "denied") in uses
    assert uses.count(("read", "plan_viewer", plan_id, pid, "ok")) >= 4  # three pages and the socket


def test_a_new_password_ends_every_viewer_link(service, admin, planned):
    _, pid, plan_id = planned
    account(admin, "admin-pw", "admin")  # admins see every patient
    other = service.login("admin-pw")
    url = link(other, pid, plan_id)
    assert page(url) == 200
    assert other.post("/api/v1/users/me/password", json={"current_password": "a-long-password",
                                                          "new_password": "another-long-password"}).status_code == 204
    assert page(url) == 404


def test_a_disabled_users_viewer_link_is_refused_and_audited(service, admin, planned, engine):
    _, pid, plan_id = planned
    uid = account(admin, "admin-off", "admin")
    url = link(service.login("admin-off"), pid, plan_id)
    assert page(url) == 200
    assert admin.patch(f"/api/v1/users/{uid}", json={"disabled": True}).status_code == 200
    assert page(url) == 404
    assert refusals(engine, user_id=uid, resource="plan_viewer", address="127.0.0.1") == [
        ("read", "plan_viewer", plan_id, pid, "ok"), ("read", "plan_viewer", plan_id, pid, "denied")]
