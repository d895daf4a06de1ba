"""Hardening of the API (in this process), on SQLite and PostgreSQL: limits on every input,
time-zoned timestamps and documented status codes, the account lifecycle, log-in protection
and the security headers.  That a revocation holds in every API process at once is
tests/service/test_api.py's."""

import json
import re
import statistics
from datetime import UTC, datetime, timedelta

import httpx
import pytest
from acldss.db.models import Token
from in_process import in_process
from paths import FRONTEND
from service import INJURED, PATIENT, wait_for
from sqlalchemy import update


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def service(request, tmp_path_factory):
    yield from in_process(tmp_path_factory.mktemp(request.param), request.param, ACLDSS_MAX_BODY_BYTES="100000",
                          ACLDSS_API_KEY_DAYS="30", ACLDSS_LOGIN_USER_FAILURES="5",
                          ACLDSS_LOGIN_ADDRESS_ATTEMPTS="60",
                          PGTZ="Europe/Berlin")  # PostgreSQL answers in Berlin, the API in UTC


def refused(response: httpx.Response, field: str) -> bool:
    """A 422 whose detail names ``field`` (in a location or a message)."""
    assert response.status_code == 422, response.text
    return any(field in ".".join(map(str, d["loc"])) or field in d["msg"] for d in response.json()["detail"])


def points(count: int, force_n: float = 10.0, translation_mm: float = 0.1) -> list[dict]:
    return [{"force_n": i * force_n, "anterior_translation_mm": i * translation_mm} for i in range(count)]


def test_a_plan_expands_to_at_most_2000_candidates(clinician, patient):
    options = {"bundles": ["single", "double"], "tibial_offsets_mm": [[i * 0.01, 0] for i in range(1001)],
               "tensions": [{"pretension_n": 40}]}
    response = clinician.post(f"/api/v1/patients/{patient['id']}/plans", json={"options": options})
    assert refused(response, "candidates") and "2002" in response.text
    spec = clinician.get("/openapi.json").json()["components"]["schemas"]["PlanOptions"]
    assert spec["properties"]["tibial_offsets_mm"]["maxItems"] == 2000


def test_a_batch_is_validated_like_single_patients_and_bounded(clinician):
    good = {**PATIENT, "lachman_tests": [INJURED]}
    bad = clinician.post("/api/v1/reports/batch", json={"patients": [good, {**good, "code": "B-2", "height_m": 0.2}]})
    assert refused(bad, "patients.1.height_m")
    no_injured = {**good, "lachman_tests": [{**INJURED, "knee": "contralateral"}]}
    assert refused(clinician.post("/api/v1/reports/batch", json={"patients": [no_injured]}), "injured")
    assert refused(clinician.post("/api/v1/reports/batch", json={"patients": [{**good, "name": "Jane"}]}), "name")
    many = [{**good, "code": f"P-{i}"} for i in range(11)]
    widest = {"bundles": ["single", "double"], "tibial_offsets_mm": [[i * 0.01, 0] for i in range(1000)],
              "tensions": [{"pretension_n": 40}]}  # 2,000 candidates, x 11 patients > 20,000
    assert refused(clinician.post("/api/v1/reports/batch", json={"patients": many, "options": widest}),
                   "at most 20000")
    spec = clinician.get("/openapi.json").json()["components"]["schemas"]
    assert spec["ReportBatchRequest"]["properties"]["patients"]["items"]["$ref"].endswith("/PatientRecord")


@pytest.mark.parametrize(("test", "field"), [
    ({**INJURED, "points": points(51)}, "points"),
    ({**INJURED, "points": points(3, force_n=300.0)}, "force_n"),
    ({**INJURED, "points": points(3, translation_mm=25.0)}, "anterior_translation_mm"),
])
def test_lachman_tests_are_bounded(clinician, patient, test, field):
    assert refused(clinician.post(f"/api/v1/patients/{patient['id']}/lachman-tests", json=test), field)
    schema = clinician.get("/openapi.json").json()["components"]["schemas"]
    assert schema["LachmanTest"]["properties"]["points"]["maxItems"] == 50
    point = next(v for k, v in schema.items() if k.endswith("inputs__LachmanPoint"))  # the protocol's has the name
    assert point["properties"]["force_n"]["maximum"] == 500


@pytest.mark.parametrize(("path", "body", "field"), [
    ("plans", {"options": {"tibial_offsets_mm": [[float("nan"), 0.0]]}}, "tibial_offsets_mm"),
    ("plans", {"options": {"femoral_offsets_mm": [[0.0, float("inf"), 0.0]]}}, "femoral_offsets_mm"),
    ("plans", {"options": {"tensions": [{"pretension_n": float("nan")}]}}, "pretension_n"),
    ("lachman-tests", {**INJURED, "flexion_deg": float("nan")}, "flexion_deg"),
    ("simulations", {"forces_n": [0.0, float("inf")]}, "forces_n"),
    ("mri", {"pcl_length_mm": float("nan")}, "pcl_length_mm"),
    ("patients", {**PATIENT, "mass_kg": float("-inf")}, "mass_kg"),
])
def test_nan_and_infinity_are_refused_naming_the_field(clinician, patient, path, body, field):
    url = "/api/v1/patients" if path == "patients" else f"/api/v1/patients/{patient['id']}/{path}"
    method = clinician.put if path == "mri" else clinician.post
    response = method(url, content=json.dumps(body), headers={"Content-Type": "application/json"})  # NaN literals
    assert refused(response, field)


def test_ids_beyond_64_bits_are_not_found(clinician):
    for pid in ("9223372036854775808", "99999999999999999999", "0"):
        for path in (f"/api/v1/patients/{pid}", f"/api/v1/patients/{pid}/lachman-tests",
                     f"/api/v1/patients/{pid}/report.pdf"):
            assert clinician.get(path).status_code == 404, path
    assert clinician.get("/api/v1/patients", params={"offset": 2**63}).status_code == 422
    assert clinician.get("/api/v1/patients", params={"offset": 2**63 - 1}).json()["items"] == []


def test_request_bodies_over_the_cap_get_413(clinician):
    big = {**PATIENT, "code": "X" * 50, "padding": "x" * 200_000}
    declared = clinician.post("/api/v1/patients", json=big)
    assert declared.status_code == 413, declared.text

    def chunks():
        yield b'{"code": "'
        for _ in range(30):
            yield b"x" * 10_000
        yield b'"}'

    streamed = clinician.post("/api/v1/patients", content=chunks(), headers={"Content-Type": "application/json"})
    assert streamed.status_code == 413, streamed.text
    assert clinician.post("/api/v1/patients", json={**PATIENT, "code": "SMALL-1"}).status_code == 201


def utc(moment: str) -> bool:
    """An RFC 3339 date-time in UTC: with its offset, never naive."""
    parsed = datetime.fromisoformat(moment)
    return parsed.tzinfo is not None and parsed.utcoffset() == timedelta(0)


def test_every_timestamp_carries_its_time_zone(clinician, patient):
    started = clinician.post(f"/api/v1/patients/{patient['id']}/simulations",
                             json={"model": "generic", "forces_n": [0, 89]})
    job = wait_for(clinician, started.json()["status_url"])
    moments = [clinician.get(f"/api/v1/patients/{patient['id']}").json()["created_at"],
               clinician.get("/api/v1/patients").json()["items"][0]["updated_at"],
               job["created_at"], job["finished_at"], clinician.get("/api/v1/jobs").json()["items"][0]["created_at"]]
    assert all(utc(m) for m in moments), moments


def test_every_status_a_route_answers_is_documented(service):
    spec = service.client().get("/openapi.json").json()
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            codes = set(operation["responses"])
            if path.startswith("/api/"):
                assert {"401", "503"} <= codes, (method, path)
            if "requestBody" in operation:
                assert {"413", "422"} <= codes, (method, path)
            if "{patient_id}" in path or "{job_id}" in path or "{batch_id}" in path:
                assert "404" in codes, (method, path)
    paths = spec["paths"]
    assert "409" in paths["/api/v1/patients"]["post"]["responses"]
    assert {"403", "409"} <= set(paths["/api/v1/users"]["post"]["responses"])
    assert "409" in paths["/api/v1/patients/{patient_id}/plans/{job_id}"]["get"]["responses"]


def log_in(service, username: str, password: str = "wrong-password!") -> httpx.Response:
    return service.client().post("/api/v1/auth/token", data={"username": username, "password": password})


def bearer(service, token: str) -> httpx.Client:
    return service.client({"Authorization": f"Bearer {token}"})


def test_logout_revokes_the_presented_token_at_once(service, clinician):
    session = service.login("dr-a")
    assert session.get("/api/v1/users/me").status_code == 200
    assert session.post("/api/v1/auth/logout").status_code == 204
    assert session.get("/api/v1/users/me").status_code == 401
    assert clinician.get("/api/v1/users/me").status_code == 200  # other log-ins stay


def test_api_keys_are_listed_expire_and_are_deleted(service, clinician):
    made = clinician.post("/api/v1/auth/api-keys", json={"name": "nightly batch"})
    assert made.status_code == 201, made.text
    key = made.json()
    assert set(key) >= {"id", "name", "expires_at", "access_token"}
    lifetime = datetime.fromisoformat(key["expires_at"]) - datetime.now(UTC)
    assert timedelta(days=29) < lifetime <= timedelta(days=30)  # ACLDSS_API_KEY_DAYS
    script = bearer(service, key["access_token"])
    assert script.get("/api/v1/users/me").status_code == 200
    listed = {k["id"]: k for k in clinician.get("/api/v1/auth/api-keys").json()}
    assert listed[key["id"]]["name"] == "nightly batch" and utc(listed[key["id"]]["last_used_at"])
    assert "access_token" not in listed[key["id"]] and all(utc(listed[key["id"]][f]) for f in ("created_at", "expires_at"))

    expiring = clinician.post("/api/v1/auth/api-keys", json={"name": "old"}).json()
    engine = service.database()
    with engine.begin() as connection:
        connection.execute(update(Token).where(Token.id == expiring["id"])
                           .values(expires_at=datetime.now(UTC) - timedelta(seconds=1)))
    engine.dispose()
    assert bearer(service, expiring["access_token"]).get("/api/v1/users/me").status_code == 401

    assert clinician.delete(f"/api/v1/auth/api-keys/{key['id']}").status_code == 204
    assert script.get("/api/v1/users/me").status_code == 401
    assert clinician.delete(f"/api/v1/auth/api-keys/{key['id']}").status_code == 404
    assert clinician.delete(f"/api/v1/auth/api-keys/{2**64}").status_code == 404
    assert key["id"] not in {k["id"] for k in clinician.get("/api/v1/auth/api-keys").json()}


def test_an_admin_disables_a_user_and_every_token_of_theirs_stops(service, admin, clinician):
    made = admin.post("/api/v1/users", json={"username": "dr-x", "password": "a-long-password"})
    assert made.status_code == 201 and made.json()["disabled"] is False
    uid = made.json()["id"]
    session = service.login("dr-x")
    key = bearer(service, session.post("/api/v1/auth/api-keys", json={"name": "k"}).json()["access_token"])
    assert key.get("/api/v1/patients").status_code == 200
    assert clinician.patch(f"/api/v1/users/{uid}", json={"disabled": True}).status_code == 403
    disabled = admin.patch(f"/api/v1/users/{uid}", json={"disabled": True})
    assert disabled.status_code == 200 and disabled.json()["disabled"] is True
    assert session.get("/api/v1/patients").status_code == 401 and key.get("/api/v1/users/me").status_code == 401
    assert log_in(service, "dr-x", "a-long-password").status_code == 401
    me = admin.get("/api/v1/users/me").json()
    assert admin.patch(f"/api/v1/users/{me['id']}", json={"disabled": True}).status_code == 409
    assert admin.patch(f"/api/v1/users/{2**63}", json={"disabled": True}).status_code == 404
    assert admin.patch(f"/api/v1/users/{uid}", json={"disabled": False}).json()["disabled"] is False
    assert service.login("dr-x").get("/api/v1/users/me").status_code == 200


def test_changing_the_password_ends_the_other_log_ins(service, admin):
    admin.post("/api/v1/users", json={"username": "dr-p", "password": "a-long-password"})
    here, elsewhere = service.login("dr-p"), service.login("dr-p")
    url = "/api/v1/users/me/password"
    assert here.post(url, json={"current_password": "not-my-password", "new_password": "another-long-one"}
                     ).status_code == 403
    assert refused(here.post(url, json={"current_password": "a-long-password", "new_password": "short-pass1"}),
                   "new_password")
    assert refused(here.post(url, json={"current_password": "a-long-password", "new_password": "Password123456"}),
                   "common")
    assert here.post(url, json={"current_password": "a-long-password", "new_password": "another-long-one"}
                     ).status_code == 204
    assert here.get("/api/v1/users/me").status_code == 200 and elsewhere.get("/api/v1/users/me").status_code == 401
    assert log_in(service, "dr-p", "a-long-password").status_code == 401
    assert service.login("dr-p", "another-long-one").get("/api/v1/users/me").status_code == 200


@pytest.mark.parametrize(("password", "why"), [("short-pass1", "12 characters"), ("qwertyuiopasdf", "common"),
                                               ("Administrator1", "common")])
def test_passwords_are_long_and_uncommon_in_the_api_and_the_cli(service, admin, password, why):
    assert refused(admin.post("/api/v1/users", json={"username": "dr-weak", "password": password}), why)
    made = service.cli("user", "create", "--username", "weak-admin", "--role", "admin", stdin=password + "\n")
    assert made.returncode == 2 and why in made.stderr


def test_an_unknown_username_costs_the_same_hash_as_a_known_one(service, admin):
    admin.post("/api/v1/users", json={"username": "dr-t", "password": "a-long-password"})

    def seconds(username: str) -> float:
        response = log_in(service, username)
        assert response.status_code == 401
        return response.elapsed.total_seconds()

    known = statistics.median(seconds("dr-t") for _ in range(4))
    unknown = statistics.median(seconds(f"nobody-{i}") for i in range(4))
    assert unknown > 0.5 * known, (unknown, known)  # without the dummy hash, ~25 times faster


@pytest.mark.slow  # 20 log-ins, each hashed
def test_failed_log_ins_per_username_are_limited_with_retry_after(service, admin):
    admin.post("/api/v1/users", json={"username": "dr-lock", "password": "a-long-password"})
    assert [log_in(service, "dr-lock").status_code for _ in range(5)] == [401] * 5  # ACLDSS_LOGIN_USER_FAILURES
    for password in ("wrong-password!", "a-long-password"):  # locked even with the right one, on every process
        locked = log_in(service, "dr-lock", password)
        assert locked.status_code == 429 and 0 < int(locked.headers["retry-after"]) <= 900, locked.text
    assert log_in(service, "dr-t", "a-long-password").status_code == 200  # other users log in
    admin.post("/api/v1/users", json={"username": "dr-ok", "password": "a-long-password"})
    for _ in range(3):  # a success forgives the failures before it
        assert [log_in(service, "dr-ok").status_code for _ in range(4)] == [401] * 4
        assert log_in(service, "dr-ok", "a-long-password").status_code == 200


def test_security_headers_on_every_answer(service, clinician):
    anonymous = service.client()
    page = anonymous.get("/")
    policy = dict(part.strip().split(" ", 1) for part in page.headers["content-security-policy"].split(";"))
    assert policy["script-src"] == "'self'" and policy["frame-ancestors"] == "'self'"
    assert "unsafe-eval" not in page.headers["content-security-policy"]
    scripts = re.findall(r"<script([^>]*)>", page.text)
    assert scripts and all("src=" in attributes for attributes in scripts)  # nothing inline to allow
    for path in FRONTEND.rglob("*.*"):
        assert not re.search(r"\son[a-z]+=|javascript:", path.read_text()), path  # no inline handlers
    answers = [page, anonymous.get("/vendor/plotly.min.js"), clinician.get("/api/v1/users/me"),
               clinician.get("/api/v1/patients/999999"), anonymous.get("/api/v1/patients"),
               service.client(url=service.viewer_url).get("/viewer/v_not-a-token/"),  # the viewer's listener
               clinician.post("/api/v1/patients", content=b"x" * 200_000)]
    assert [a.status_code for a in answers] == [200, 200, 200, 404, 401, 404, 413]
    for answer in answers:
        assert answer.headers["x-content-type-options"] == "nosniff", answer.url
        assert answer.headers["referrer-policy"] == "no-referrer"
        framing = service.url if answer is answers[5] else "'self'"  # the app's page frames the viewer
        assert f"frame-ancestors {framing}" in answer.headers["content-security-policy"], answer.url
    for answer in answers[2:]:
        assert answer.headers["cache-control"] == "no-store", answer.url
    viewer = dict(part.strip().split(" ", 1) for part in answers[5].headers["content-security-policy"].split(";"))
    # viser's own client: its websocket to the viewer's own origin, to no other host
    assert viewer["connect-src"] == f"'self' {service.viewer_url.replace('http', 'ws', 1)} data: blob:"
    assert "'wasm-unsafe-eval'" in viewer["script-src"]
    # no API pages that load a CDN's scripts into the app's origin; the OpenAPI document stays
    assert [anonymous.get(path).status_code for path in ("/docs", "/redoc", "/openapi.json")] == [
        404, 404, 200]


def test_an_admins_rename_to_a_taken_code_is_a_conflict(service, admin, clinician):
    """The owner's codes are what must stay unique, whoever edits: 409 naming the code (a 503
    'database unavailable' before)."""
    first = clinician.post("/api/v1/patients", json={**PATIENT, "code": "RENAME-1"}).json()
    clinician.post("/api/v1/patients", json={**PATIENT, "code": "RENAME-2"})
    renamed = admin.put(f"/api/v1/patients/{first['id']}", json={**PATIENT, "code": "RENAME-2"})
    assert renamed.status_code == 409 and "RENAME-2" in renamed.text
    assert clinician.get(f"/api/v1/patients/{first['id']}").json()["code"] == "RENAME-1"


@pytest.mark.slow  # 60 log-ins, each hashed
def test_log_ins_per_client_address_are_limited_last(service):
    """Last in the module: it spends the address's allowance (ACLDSS_LOGIN_ADDRESS_ATTEMPTS)."""
    answers = [log_in(service, f"guess-{i}") for i in range(60)]
    codes = [a.status_code for a in answers]
    assert 429 in codes and set(codes) == {401, 429}, codes
    assert set(codes[codes.index(429):]) == {429}
    assert int(answers[-1].headers["retry-after"]) > 0
    assert log_in(service, "dr-t", "a-long-password").status_code == 429  # every username from this address
