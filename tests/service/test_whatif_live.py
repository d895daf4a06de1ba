"""What-if over HTTP against a started server, where the server's own event loop and
websocket handling are what is tested: the websocket for dragging answers the newest
position, wants the owner's token first, refuses bad frames in words (uvicorn's frame
limit among them) and closes when its log-in ends, sockets are capped; a 2,000-candidate
plan is read while the one API process answers other requests.  The rest of what-if is
tests/api/test_whatif_api.py's (in process)."""

import contextlib
import json
import threading

import httpx
import pytest
from acldss.db.models import AuditEntry, Result
from service import planned_patient
from sqlalchemy import select, update
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

PATIENT = {"code": "WHATIF-1", "birth_year": 1990, "sex": "male", "height_m": 1.80, "mass_kg": 80.0,
           "injured_side": "right"}
INJURED = {"device": "KT-1000", "flexion_deg": 25, "knee": "injured", "date": "2026-12-01",
           "points": [{"force_n": 0, "anterior_translation_mm": 0.0}, {"force_n": 30, "anterior_translation_mm": 3.2},
                      {"force_n": 67, "anterior_translation_mm": 6.4}, {"force_n": 89, "anterior_translation_mm": 7.6},
                      {"force_n": 134, "anterior_translation_mm": 9.6}]}
PLAN = {"options": {"bundles": ["single"], "tibial_offsets_mm": [[0, 0], [5, 0]], "tensions": [{"pretension_n": 40}]}}


@pytest.fixture(scope="module")
def service(start_service):
    # one API process: a request that blocked its event loop would hold every other request
    return start_service("whatif", api_workers=1)


@pytest.fixture(scope="module")
def planned(service):
    doctor, pid, job = planned_patient(service, "dr-what", PATIENT, INJURED, PLAN)
    return doctor, pid, job["id"], doctor.get(job["result_url"]).json()


def live(service, pid, plan_id):
    return connect(f"ws://127.0.0.1:{service.port}/api/v1/patients/{pid}/plans/{plan_id}/what-if/live")


def test_a_dragged_tunnel_over_the_websocket_answers_the_newest_position(service, planned):
    """Five positions sent at once, as a drag sends them: the first is simulated, the four
    that arrive meanwhile replace each other, so the next answer is the fifth's, which is
    what the REST what-if gives for it."""
    doctor, pid, plan_id, _ = planned
    token = doctor.headers["Authorization"].split()[1]
    with live(service, pid, plan_id) as socket:
        socket.send(json.dumps({"token": token}))
        for seq in range(1, 6):
            socket.send(json.dumps({"seq": seq, "position": {"tibial_offset_mm": [0.5 * seq, 0.0]}}))
        answers = []
        while not answers or answers[-1]["seq"] != 5:
            answers.append(json.loads(socket.recv(timeout=120)))
        assert len(answers) < 5 and [a["seq"] for a in answers] == sorted(a["seq"] for a in answers)
        rest = doctor.post(f"/api/v1/patients/{pid}/plans/{plan_id}/what-if",
                           json={"tibial_offset_mm": [2.5, 0.0]}, timeout=120).json()
        assert answers[-1]["candidate"]["strain_error"] == pytest.approx(rest["strain_error"], abs=1e-12)
        socket.send(json.dumps({"seq": 6, "position": {"tibial_offset_mm": [1.0]}}))
        refused = json.loads(socket.recv(timeout=60))
        assert refused["seq"] == 6 and "tibial_offset_mm" in refused["error"]


def test_the_websocket_wants_the_owners_token_first(service, planned):
    _, pid, plan_id, _ = planned
    other = service.user("dr-live-other", "clinician")
    for first in ({"token": "not-a-token"}, {"token": other.headers["Authorization"].split()[1]}, {"seq": 1}):
        with live(service, pid, plan_id) as socket:
            socket.send(json.dumps(first))
            with pytest.raises(ConnectionClosed) as closed:
                socket.recv(timeout=30)
            assert closed.value.rcvd.code == 1008
    engine = service.database()  # each refusal audited, the other clinician's by name
    with engine.connect() as connection:
        refused = connection.execute(select(AuditEntry.user_id).where(
            AuditEntry.resource == "plan_what_if_live", AuditEntry.resource_id == plan_id,
            AuditEntry.outcome == "denied")).scalars().all()
    engine.dispose()
    other_id = other.get("/api/v1/users/me").json()["id"]
    assert len(refused) >= 2 and other_id in refused


def closed_code(socket, timeout_s: float = 30) -> int:
    """The code the server closed ``socket`` with (answers before it are read past)."""
    with pytest.raises(ConnectionClosed) as closed:
        while True:
            socket.recv(timeout=timeout_s)
    return closed.value.rcvd.code


def test_bad_frames_are_refused_in_words_not_tracebacks(service, planned):
    """Each is closed with its own code: 1011 would be an exception in the handler."""
    doctor, pid, plan_id, _ = planned
    token = doctor.headers["Authorization"].split()[1]
    healthz = []
    with live(service, pid, plan_id) as socket:
        socket.send(b"\x00binary")
        assert closed_code(socket) == 1003
    with live(service, pid, plan_id) as socket:
        socket.send(json.dumps({"token": 123}))
        assert closed_code(socket) == 1008
    with live(service, pid, plan_id) as socket:  # past the handler's own limit, within uvicorn's
        socket.send(json.dumps({"token": token, "padding": "x" * 20_000}))
        assert closed_code(socket) == 1009
    with live(service, pid, plan_id) as socket:  # past uvicorn's: refused before anyone parses it
        socket.send(json.dumps({"token": "x" * 3_000_000}))
        healthz.append(httpx.get(f"{service.url}/healthz").elapsed.total_seconds())
        assert closed_code(socket) == 1009
    with live(service, pid, plan_id) as socket:
        socket.send(json.dumps({"token": token}))
        with contextlib.suppress(ConnectionClosed):  # the server may close it before the last is sent
            for seq in range(200):  # far faster than a hand
                socket.send(json.dumps({"seq": seq, "position": {"tibial_offset_mm": [0.0, 0.0]}}))
        assert closed_code(socket, timeout_s=120) == 1008
    assert max(healthz) < 5.0  # the server kept answering (a 3 MB frame is not parsed)


def test_an_open_socket_closes_when_its_log_in_ends_and_sockets_are_capped(service, planned):
    doctor, pid, plan_id, _ = planned
    session = service.login("dr-what")  # a log-in of its own, ended below
    token = session.headers["Authorization"].split()[1]
    with live(service, pid, plan_id) as socket:
        socket.send(json.dumps({"token": token}))
        socket.send(json.dumps({"seq": 1, "position": {"tibial_offset_mm": [0.0, 0.0]}}))
        assert "candidate" in json.loads(socket.recv(timeout=120))
        assert session.post("/api/v1/auth/logout").status_code in (200, 204)
        assert closed_code(socket, timeout_s=30) == 4401
    admin = service.user("admin-live", "admin")  # sees every patient, and has no socket open yet
    admin_token = admin.headers["Authorization"].split()[1]
    sockets = []
    try:
        for _ in range(4):  # open: each answers a position
            sockets.append(live(service, pid, plan_id))
            sockets[-1].send(json.dumps({"token": admin_token}))
            sockets[-1].send(json.dumps({"seq": 1, "position": {"tibial_offset_mm": [0.0, 0.0]}}))
            assert json.loads(sockets[-1].recv(timeout=120))["seq"] == 1
        sockets.append(live(service, pid, plan_id))
        sockets[-1].send(json.dumps({"token": admin_token}))
        assert closed_code(sockets[-1]) == 1013
    finally:
        for socket in sockets:
            socket.close()


def test_a_2000_candidate_plan_is_read_while_other_requests_are_answered(service, planned):
    """The plan's stored result grown to 2,000 candidates (some 80 MB of JSON): reading it
    leaves the one API process free to answer /healthz meanwhile (the result is sent as
    stored, read off the event loop); put back afterwards for the module's other tests."""
    doctor, pid, plan_id, plan = planned
    engine = service.database()
    with engine.begin() as connection:
        stored = connection.execute(select(Result.data).where(Result.job_id == plan_id)).scalar_one()
        grown = {**plan, "candidates": [{**c, "id": f"{c['id']}-{k}"} for k in range(1000) for c in plan["candidates"]]}
        connection.execute(update(Result).where(Result.job_id == plan_id).values(data=grown))
    try:
        latencies, reading = [], threading.Event()

        def poll() -> None:
            while not reading.is_set():
                pass
            while reading.is_set():
                latencies.append(httpx.get(f"{service.url}/healthz", timeout=60).elapsed.total_seconds())

        poller = threading.Thread(target=poll)
        poller.start()
        reading.set()
        read = doctor.get(f"/api/v1/patients/{pid}/plans/{plan_id}", timeout=300)
        reading.clear()
        poller.join()
        assert read.status_code == 200 and len(read.json()["candidates"]) == 2000
        assert latencies and max(latencies) < read.elapsed.total_seconds() / 3, (max(latencies), read.elapsed)
    finally:
        with engine.begin() as connection:
            connection.execute(update(Result).where(Result.job_id == plan_id).values(data=stored))
        engine.dispose()
