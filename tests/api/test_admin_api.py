"""The admin's API (in this process): accounts listed, created, disabled and enabled again, a
password change forced; the audit log filtered by user, patient, action and time and exported
as CSV. Each for admins only (a clinician's try is a 403 and an audit row), each audited, bad
input a 422 naming its field."""

import csv
import io
from datetime import datetime, timedelta

import pytest
from acldss.db.models import AuditEntry
from in_process import in_process
from service import PATIENT, patient_of
from sqlalchemy import select


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    yield from in_process(tmp_path_factory.mktemp("admin"))


def last_audit(service) -> AuditEntry:
    with service.database().connect() as connection:
        return connection.execute(select(AuditEntry).order_by(AuditEntry.id.desc()).limit(1)).first()


def token_of(service, username, password="a-long-password"):
    return service.client().post("/api/v1/auth/token", data={"username": username, "password": password})


def loc(response) -> list[str]:
    assert response.status_code == 422, response.text
    return [".".join(map(str, d["loc"])) for d in response.json()["detail"]]


def test_a_clinician_is_created_listed_disabled_and_enabled_again(service, admin):
    made = admin.post("/api/v1/users", json={"username": "dr-list", "password": "a-long-password"})
    assert made.status_code == 201, made.text
    user = made.json()
    assert user["role"] == "clinician" and not user["disabled"] and not user["must_change_password"]
    assert (last_audit(service).action, last_audit(service).resource) == ("create", "user")
    listed = admin.get("/api/v1/users").json()
    assert listed["total"] == len(listed["items"]) >= 2
    assert [u["username"] for u in listed["items"]] == sorted(u["username"] for u in listed["items"])
    assert next(u for u in listed["items"] if u["id"] == user["id"])["created_at"]
    assert (last_audit(service).action, last_audit(service).resource) == ("read", "users")

    doctor = service.login("dr-list")
    assert doctor.get("/api/v1/users/me").status_code == 200
    disabled = admin.patch(f"/api/v1/users/{user['id']}", json={"disabled": True})
    assert disabled.status_code == 200 and disabled.json()["disabled"]
    entry = last_audit(service)
    assert (entry.action, entry.resource, entry.resource_id) == ("update", "user", str(user["id"]))
    assert doctor.get("/api/v1/users/me").status_code == 401  # at once
    assert token_of(service, "dr-list").status_code == 401
    assert admin.patch(f"/api/v1/users/{user['id']}", json={"disabled": False}).json()["disabled"] is False
    assert token_of(service, "dr-list").status_code == 200


def test_a_clinician_is_refused_every_admin_route_and_each_refusal_audited(service, clinician):
    for method, path, resource in (("GET", "/api/v1/users", "user"), ("PATCH", "/api/v1/users/1", "user"),
                                   ("GET", "/api/v1/audit", "audit_log"), ("GET", "/api/v1/audit.csv", "audit_log")):
        answer = clinician.request(method, path, json={"disabled": True} if method == "PATCH" else None)
        assert answer.status_code == 403, (path, answer.text)
        entry = last_audit(service)
        assert (entry.outcome, entry.resource) == ("denied", resource), path
    assert clinician.post("/api/v1/users", json={"username": "dr-sneaky", "password": "a-long-password"}
                          ).status_code == 403


@pytest.mark.parametrize(("body", "field"), [
    ({"username": "x", "password": "a-long-password"}, "body.username"),
    ({"username": "dr-weak", "password": "short"}, "body.password"),
    ({"username": "dr-ok", "password": "a-long-password", "must_change_password": "perhaps"},
     "body.must_change_password"),
])
def test_a_bad_account_is_refused_naming_its_field(admin, body, field):
    assert field in loc(admin.post("/api/v1/users", json=body))


def test_a_forced_password_change_holds_until_the_user_chooses_one(service, admin):
    made = admin.post("/api/v1/users", json={"username": "dr-first", "password": "chosen-by-the-admin",
                                             "must_change_password": True}).json()
    assert made["must_change_password"]
    refused = token_of(service, "dr-first", "chosen-by-the-admin")
    assert refused.status_code == 403 and "password-change" in refused.json()["detail"]
    entry = last_audit(service)
    assert (entry.action, entry.resource, entry.outcome, entry.user_id) == ("create", "session", "denied", made["id"])

    change = service.client().post
    url = "/api/v1/auth/password-change"
    wrong = change(url, json={"username": "dr-first", "current_password": "not-it-at-all", "new_password": "mine-now-1234"})
    assert wrong.status_code == 401
    assert last_audit(service).outcome == "failed"
    same = change(url, json={"username": "dr-first", "current_password": "chosen-by-the-admin",
                             "new_password": "chosen-by-the-admin"})
    assert loc(same) == ["body.new_password"] and "chosen-by-the-admin" not in same.text  # never echoed
    assert loc(change(url, json={"username": "dr-first", "current_password": "chosen-by-the-admin",
                                 "new_password": "password1234"})) == ["body.new_password"]  # a common one
    done = change(url, json={"username": "dr-first", "current_password": "chosen-by-the-admin",
                             "new_password": "mine-now-1234"})
    assert done.status_code == 200, done.text
    me = service.client({"Authorization": f"Bearer {done.json()['access_token']}"}).get("/api/v1/users/me").json()
    assert me["username"] == "dr-first" and not me["must_change_password"]
    assert token_of(service, "dr-first", "chosen-by-the-admin").status_code == 401
    assert token_of(service, "dr-first", "mine-now-1234").status_code == 200

    # forced on a user who is logged in: their log-ins end at once, the next one waits for a new password
    doctor = service.login("dr-first", "mine-now-1234")
    forced = admin.patch(f"/api/v1/users/{made['id']}", json={"must_change_password": True})
    assert forced.status_code == 200 and forced.json()["must_change_password"]
    assert doctor.get("/api/v1/users/me").status_code == 401
    assert token_of(service, "dr-first", "mine-now-1234").status_code == 403
    lifted = admin.patch(f"/api/v1/users/{made['id']}", json={"must_change_password": False})
    assert not lifted.json()["must_change_password"]
    assert token_of(service, "dr-first", "mine-now-1234").status_code == 200


def test_an_admin_cannot_force_or_disable_themself_and_a_patch_must_change_something(service, admin):
    me = admin.get("/api/v1/users/me").json()
    assert admin.patch(f"/api/v1/users/{me['id']}", json={"must_change_password": True}).status_code == 409
    assert admin.patch(f"/api/v1/users/{me['id']}", json={"disabled": True}).status_code == 409
    assert loc(admin.patch(f"/api/v1/users/{me['id']}", json={})) == ["body"]
    assert loc(admin.patch(f"/api/v1/users/{me['id']}", json={"disabled": "maybe"})) == ["body.disabled"]
    assert admin.patch("/api/v1/users/999999", json={"disabled": True}).status_code == 404


@pytest.fixture(scope="module")
def history(service, admin):
    """Two clinicians' doings: one's patient made, read and edited, the other's refused
    log-in under a username a spreadsheet would run."""
    one = service.user("dr-audit-1", "clinician")
    two = service.user("dr-audit-2", "clinician")
    pid = patient_of(one, {**PATIENT, "code": "AUD-1"})["id"]
    one.get(f"/api/v1/patients/{pid}")
    one.put(f"/api/v1/patients/{pid}", json={**PATIENT, "code": "AUD-1", "mass_kg": 62.0})
    two.get("/api/v1/patients")
    assert token_of(service, "=HYPERLINK(\"x\")", "whatever-it-is").status_code == 401
    ids = {u["username"]: u["id"] for u in admin.get("/api/v1/users?limit=500").json()["items"]}
    return {"one": ids["dr-audit-1"], "two": ids["dr-audit-2"], "patient": pid}


def test_the_audit_log_is_filtered_by_user_patient_action_and_time(service, admin, history):
    everything = admin.get("/api/v1/audit", params={"limit": 500}).json()
    assert everything["total"] == len(everything["items"]) > 5
    assert [e["id"] for e in everything["items"]] == sorted((e["id"] for e in everything["items"]), reverse=True)
    mine = admin.get("/api/v1/audit", params={"user_id": history["one"], "limit": 500}).json()["items"]
    assert mine and {e["user_id"] for e in mine} == {history["one"]} and {e["username"] for e in mine} == {"dr-audit-1"}
    assert {(e["action"], e["resource"]) for e in mine} >= {("create", "patient"), ("read", "patient"),
                                                            ("update", "patient")}
    theirs = admin.get("/api/v1/audit", params={"patient_id": history["patient"], "limit": 500}).json()["items"]
    assert theirs and {e["patient_id"] for e in theirs} == {history["patient"]}
    updates = admin.get("/api/v1/audit", params={"patient_id": history["patient"], "action": "update"}).json()
    assert [(e["action"], e["resource"]) for e in updates["items"]] == [("update", "patient")]
    refused = admin.get("/api/v1/audit", params={"outcome": "failed", "resource": "session"}).json()["items"]
    assert any(e["typed_username"] == '=HYPERLINK("x")' and e["user_id"] is None for e in refused)

    moments = sorted(datetime.fromisoformat(e["at"]) for e in mine)
    middle = moments[len(moments) // 2]
    later = admin.get("/api/v1/audit", params={"user_id": history["one"], "since": middle.isoformat()}).json()
    assert later["items"] and all(datetime.fromisoformat(e["at"]) >= middle for e in later["items"])
    earlier = admin.get("/api/v1/audit", params={"user_id": history["one"], "until": middle.isoformat()}).json()
    assert later["total"] + earlier["total"] >= len(mine)  # the middle moment in both
    assert all(datetime.fromisoformat(e["at"]) <= middle for e in earlier["items"])
    naive = middle.replace(tzinfo=None).isoformat()  # no offset: UTC, as the log is written
    assert admin.get("/api/v1/audit", params={"user_id": history["one"], "since": naive}).json()["total"] == \
        later["total"]
    future = (moments[-1] + timedelta(days=1)).isoformat()
    assert admin.get("/api/v1/audit", params={"since": future}).json()["total"] == 0

    entry = last_audit(service)
    assert (entry.action, entry.resource, entry.user_id) == ("read", "audit_log", admin.get("/api/v1/users/me")
                                                             .json()["id"])


@pytest.mark.parametrize(("params", "field"), [
    ({"action": "delete-everything"}, "query.action"), ({"since": "yesterday"}, "query.since"),
    ({"since": "2026-02-01T00:00:00Z", "until": "2026-01-01T00:00:00Z"}, "query.until"),
    ({"user_id": 0}, "query.user_id"), ({"outcome": "fine"}, "query.outcome"), ({"limit": 501}, "query.limit"),
])
def test_bad_filters_are_refused_naming_the_field(admin, params, field):
    assert loc(admin.get("/api/v1/audit", params=params)) == [field]
    if "limit" not in params:
        assert loc(admin.get("/api/v1/audit.csv", params=params)) == [field]


def test_the_csv_export_holds_the_filtered_rows(service, admin, history):
    params = {"user_id": history["one"]}
    exported = admin.get("/api/v1/audit.csv", params=params)
    assert exported.status_code == 200 and exported.headers["content-type"].startswith("text/csv")
    assert "attachment" in exported.headers["content-disposition"]
    assert (last_audit(service).resource, last_audit(service).resource_id) == ("audit_log", "csv")
    rows = list(csv.DictReader(io.StringIO(exported.text)))
    listed = admin.get("/api/v1/audit", params={**params, "limit": 500}).json()["items"]
    assert [int(r["id"]) for r in rows] == [e["id"] for e in listed]
    assert rows[0].keys() == {"id", "at", "user_id", "username", "typed_username", "action", "resource",
                              "resource_id", "patient_id", "outcome", "address"}
    assert {r["username"] for r in rows} == {"dr-audit-1"}
    assert [datetime.fromisoformat(r["at"]) for r in rows] == [datetime.fromisoformat(e["at"]) for e in listed]

    refusals = list(csv.DictReader(io.StringIO(admin.get("/api/v1/audit.csv", params={"outcome": "failed"}).text)))
    typed = [r["typed_username"] for r in refusals if r["typed_username"].lstrip("'").startswith("=HYPERLINK")]
    assert typed == ["'=HYPERLINK(\"x\")"]  # a formula kept as text, not run by a spreadsheet
