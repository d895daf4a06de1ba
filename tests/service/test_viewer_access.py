"""The viewer's link over HTTP and its websocket on a started server: the viewer answers
on its own listener (its own origin) and the app's listener not at all, another site's
page is refused, an open socket is closed when its link expires or stops holding (its
log-in ended, a new password, its user disabled), every use of a link is audited, refused
or not, and a deleted patient's viewer answers 404."""

from datetime import timedelta

import httpx
import numpy as np
import pytest
import viser
import websockets.sync.client
from acldss.db.models import AuditEntry, Token, TokenKind, now
from service import INJURED, PATIENT, SMALL_PLAN, planned_patient, wait_for
from sqlalchemy import create_engine, select, update
from viser_client import ViserClient
from websockets.exceptions import ConnectionClosed, InvalidStatus


@pytest.fixture(scope="module")
def service(start_service):
    return start_service("viewer")


@pytest.fixture(scope="module")
def planned(service):
    doctor, pid, plan = planned_patient(service, "dr-view", PATIENT, INJURED, SMALL_PLAN)
    return doctor, pid, plan["id"]


def link(doctor, pid, plan_id) -> str:
    opened = doctor.post(f"/api/v1/patients/{pid}/plans/{plan_id}/viewer")
    assert opened.status_code == 201, opened.text
    return opened.json()["url"].rstrip("/")


def connect(url, **options):
    """A socket as viser's own client opens it (its protocol version, messages unbounded)."""
    return websockets.sync.client.connect(url.replace("http://", "ws://"), max_size=None,
                                          subprotocols=[f"viser-v{viser.__version__}"], **options)


def close_code(socket) -> int:
    with pytest.raises(ConnectionClosed) as closed:
        while True:
            socket.recv(timeout=30)
    return closed.value.rcvd.code


def test_the_viewer_has_a_listener_and_origin_of_its_own(service, planned):
    url = link(*planned)
    assert url.startswith(f"{service.viewer_url}/viewer/")
    on_app = url.replace(service.viewer_url, service.url)
    assert httpx.get(url + "/", timeout=60).status_code == 200
    assert httpx.get(on_app + "/").status_code == 404  # the app's origin never serves viewer script
    with pytest.raises(InvalidStatus):
        connect(on_app)
    assert httpx.get(f"{service.viewer_url}/api/v1/users/me", headers=planned[0].headers).status_code == 404
    assert httpx.get(f"{service.viewer_url}/").status_code == 404  # nor the viewer's the web app
    page = httpx.get(url + "/")
    policy = dict(part.strip().split(" ", 1) for part in page.headers["content-security-policy"].split(";"))
    assert policy["frame-ancestors"] == service.url and "x-frame-options" not in page.headers
    app_policy = dict(part.strip().split(" ", 1)
                      for part in httpx.get(f"{service.url}/").headers["content-security-policy"].split(";"))
    assert app_policy["frame-src"] == service.viewer_url


def test_another_sites_page_may_not_open_the_socket(service, planned):
    url = link(*planned)
    for foreign in ("https://evil.example", service.url):  # the app's own pages hold no viewer
        with pytest.raises(InvalidStatus) as refused:
            connect(url, origin=foreign)
        assert refused.value.response.status_code == 403
    own = connect(url, origin=service.viewer_url)
    own.recv(timeout=30)  # the scene begins to arrive
    own.close()


def test_an_open_socket_closes_when_its_link_expires(service, planned):
    url = link(*planned)
    engine = create_engine(f"sqlite:///{service.env['ACLDSS_DATA_DIR']}/acldss.db")
    with engine.begin() as connection:  # the link now has three seconds left
        connection.execute(update(Token).where(Token.kind == TokenKind.VIEWER)
                           .values(expires_at=now() + timedelta(seconds=3)))
    engine.dispose()
    with connect(url) as socket:
        assert close_code(socket) == 4401
    assert httpx.get(f"{url}/").status_code == 404


def test_a_plans_viewer_shows_its_newest_optimum(service, planned):
    """A plan optimised before its viewer opens: the viewer draws the optimise job's region."""
    doctor, pid, _ = planned
    fresh = wait_for(doctor, doctor.post(f"/api/v1/patients/{pid}/plans", json=SMALL_PLAN).json()["status_url"])
    optimised = wait_for(doctor, doctor.post(f"/api/v1/patients/{pid}/plans/{fresh['id']}/optimise",
                                             json={}).json()["status_url"], timeout_s=600)
    assert optimised["status"] == "succeeded", optimised
    region = doctor.get(optimised["result_url"]).json()["region_tibial_mm"]
    client = ViserClient(url=link(doctor, pid, fresh["id"]).replace("http://", "ws://"))
    try:
        messages = client.receive(quiet_s=2.0, limit_s=60.0)
    finally:
        client.close()
    drawn = [m for m in messages if m["type"] == "LineSegmentsMessage" and m["name"] == "/tibia/optimum_region"]
    assert drawn and np.asarray(drawn[-1]["props"]["points"]).reshape(-1, 2, 3).shape[0] == len(region)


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


def page(url: str) -> int:
    return httpx.get(f"{url}/", timeout=60).status_code


def test_a_viewer_link_ends_with_the_log_in_that_made_it(service, planned, engine):
    _, pid, plan_id = planned
    ending, staying = service.login("dr-view"), service.login("dr-view")
    ended, kept = link(ending, pid, plan_id), link(staying, pid, plan_id)
    assert page(ended) == 200 and page(kept) == 200
    socket = connect(ended)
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



def test_a_deleted_patients_viewer_is_gone(service, planned):
    doctor, pid, plan_id = planned
    url = link(doctor, pid, plan_id)
    assert httpx.get(f"{url}/", timeout=60).status_code == 200
    assert doctor.delete(f"/api/v1/patients/{pid}").status_code == 204
    assert httpx.get(f"{url}/").status_code == 404
    with pytest.raises(InvalidStatus) as refused:
        connect(url)
    assert refused.value.response.status_code == 403
