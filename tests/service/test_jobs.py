"""Jobs under failure, on real processes: a killed worker, two workers racing, the database
restarting, an API that dies between commit and enqueue; and the migrations against the
models.  Time limits, fairness and per-user bounds are tests/api/test_job_queue.py's."""

import base64
import json
import signal
import time

import httpx
import pytest
from acldss.db.migrate import alembic_config, upgrade
from acldss.db.models import Base, Job, Result
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from service import (
    INJURED,
    PATIENT,
    Service,
    empty_database,
    environment,
    free_port,
    private_postgres,
    reset_redis,
    wait_for,
)
from sqlalchemy import JSON, bindparam, create_engine, func, select, text


def database(service: Service):
    return create_engine(service.env.get("ACLDSS_DATABASE_URL")
                         or f"sqlite:///{service.env['ACLDSS_DATA_DIR']}/acldss.db")


@pytest.fixture(scope="module")
def bare(tmp_path_factory):
    """A server without workers (each test starts its own and stops them), a 2 s lease."""
    svc = Service(environment(tmp_path_factory.mktemp("bare"), "sqlite", ACLDSS_LEASE_SECONDS="2"), free_port())
    svc.serve(workers=0)
    yield svc
    svc.stop()


def setup_patient(service: Service, username: str = "dr-k"):
    client = service.user(username, "clinician")
    pid = client.post("/api/v1/patients", json=PATIENT).json()["id"]
    assert client.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED).status_code == 201
    return client, pid


def test_a_killed_worker_loses_no_job(bare):
    client, pid = setup_patient(bare)
    # 8 starts: seconds of work after the first is done, so the kill lands mid-calibration on a
    # fast engine too (the job's status just after the kill says it did)
    job_url = client.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 8}).json()["status_url"]
    first = bare.start("worker", "--workers", "1")
    running = wait_for(client, job_url, until=("running",))
    deadline = time.monotonic() + 120
    while client.get(job_url).json()["progress"] <= 0.0:  # the search under way: knee simulations counted
        assert time.monotonic() < deadline, "the calibration never reported progress"
        time.sleep(0.1)
    bare.kill(first)  # SIGKILL, mid-calibration
    assert client.get(job_url).json()["status"] == "running"  # its lease has not run out yet
    second = bare.start("worker", "--workers", "1")
    job = wait_for(client, job_url)
    bare.kill(second, signal.SIGTERM)  # the server's next test starts workers of its own
    assert job["status"] == "succeeded" and job["attempts"] == running["attempts"] + 1
    engine = database(bare)
    with engine.connect() as connection:
        assert connection.scalar(select(func.count()).select_from(Result).where(Result.job_id == job["id"])) == 1
    engine.dispose()


def test_two_workers_never_run_a_job_twice(bare):
    client, pid = setup_patient(bare, "dr-two")
    # calibrations, not single simulations: each takes long enough that the first worker cannot
    # drain the queue before the second has started
    urls = [client.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 4, "seed": i}).json()["status_url"]
            for i in range(16)]
    bare.start("worker", "--workers", "1")
    bare.start("worker", "--workers", "1")
    jobs = [wait_for(client, url) for url in urls]
    owner = client.get("/api/v1/users/me").json()["id"]
    assert all(j["status"] == "succeeded" for j in jobs)
    assert all(j["attempts"] == 1 for j in jobs)  # every claim is an execution: one each
    engine = database(bare)
    with engine.connect() as connection:
        assert connection.scalar(select(func.count()).select_from(Result).join(Job).where(Job.owner_id == owner)) == 16
        workers = connection.scalars(select(Job.worker_id).where(Job.owner_id == owner)).all()
    engine.dispose()
    assert len({w.rsplit(":", 1)[0] for w in workers}) == 2  # both workers took jobs


def test_postgres_restart_gives_503_then_recovers(tmp_path):
    """On a PostgreSQL server of the test's own, so that the machine's stays up for the tests
    running beside this one."""
    reset_redis()
    with private_postgres() as (url, control):
        svc = Service({**environment(tmp_path, "postgresql"), "ACLDSS_DATABASE_URL": url}, free_port())
        svc.serve(workers=0)
        try:
            client, pid = setup_patient(svc)
            control("stop")
            try:
                down = client.get(f"/api/v1/patients/{pid}")
                created = client.post("/api/v1/patients", json={**PATIENT, "code": "DURING-OUTAGE"})
                assert down.status_code == 503 and created.status_code == 503
                assert httpx.get(f"{svc.url}/readyz").status_code == 503
            finally:
                control("start")
            deadline = time.monotonic() + 30
            while client.get(f"/api/v1/patients/{pid}").status_code != 200 and time.monotonic() < deadline:
                time.sleep(0.5)
            assert client.get(f"/api/v1/patients/{pid}").status_code == 200
            codes = [p["code"] for p in client.get("/api/v1/patients").json()["items"]]
            assert codes == [PATIENT["code"]]  # nothing half-written during the outage
            assert client.post("/api/v1/patients", json={**PATIENT, "code": "AFTER"}).status_code == 201
        finally:
            svc.stop()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_migrations_build_exactly_the_models(backend, tmp_path):
    url = empty_database(backend, tmp_path)
    upgrade(url)
    engine = create_engine(url)
    with engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
        head = ScriptDirectory.from_config(alembic_config(url)).get_current_head()
        assert connection.scalar(text("SELECT version_num FROM alembic_version")) == head
    engine.dispose()
    assert differences == []


def until_finished(engine, job_id: str, timeout_s: float = 120) -> Job:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with engine.connect() as connection:
            job = connection.execute(select(Job).where(Job.id == job_id)).first()
        if job.status in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.3)
    raise AssertionError(f"job {job_id} never finished: {job.status}")


def test_a_job_committed_but_never_enqueued_runs_once(tmp_path):
    """The API commits the job, cannot reach the queue, and dies: the job was in the outbox
    with its row, so a worker's dispatcher sends it later, and it runs once."""
    env = environment(tmp_path, "sqlite")
    cut_off = Service({**env, "ACLDSS_QUEUE_URL": "redis://127.0.0.1:1/0"}, free_port())  # nothing listens there
    api = cut_off.serve(workers=0, ready="/healthz")
    try:
        client, pid = setup_patient(cut_off)
        created = client.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 2})
        assert created.status_code == 202  # accepted: the outbox holds it
        job_id = created.json()["job_id"]
        engine = database(cut_off)
        with engine.connect() as connection:
            assert connection.execute(select(Job.status, Job.dispatch_pending).where(Job.id == job_id)).one() == (
                "queued", True)
        cut_off.kill(api)  # SIGKILL: nothing of the API runs after this
    finally:
        cut_off.stop()
    workers = Service(env, free_port())
    workers.start("worker", "--workers", "1")
    try:
        job = until_finished(engine, job_id)
        assert job.status == "succeeded" and job.attempts == 1
        with engine.connect() as connection:
            assert connection.scalar(select(func.count()).select_from(Result).where(Result.job_id == job_id)) == 1
    finally:
        workers.stop()
        engine.dispose()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_report_files_move_out_of_their_results(backend, tmp_path):
    """Migration 0006: a report job's base64 PDF in its result becomes an artefact, and a
    queued job that may never have reached the queue is marked for the dispatcher."""
    url = empty_database(backend, tmp_path)
    command.upgrade(alembic_config(url), "0005")
    engine = create_engine(url)
    pdf = b"%PDF-1.4 a report"
    with engine.begin() as connection:
        connection.execute(text("INSERT INTO users (id, username, password_hash, role, disabled, created_at) "
                                "VALUES (1, 'dr', 'x', 'clinician', false, CURRENT_TIMESTAMP)"))
        for job_id, status in (("r1", "succeeded"), ("q1", "queued")):
            connection.execute(text(
                "INSERT INTO jobs (id, kind, owner_id, status, progress, message, inputs, attempts, max_attempts, "
                "cancel_requested, created_at) VALUES (:id, 'report', 1, :status, 0, '', '{}', 0, 3, false, "
                "CURRENT_TIMESTAMP)"), {"id": job_id, "status": status})
        connection.execute(text("INSERT INTO results (job_id, data, created_at) VALUES ('r1', :data, "
                                "CURRENT_TIMESTAMP)").bindparams(bindparam("data", type_=JSON)),
                           {"data": {"summary": {"code": "P"}, "files": {"pdf": base64.b64encode(pdf).decode()}}})
    upgrade(url)
    with engine.connect() as connection:
        assert connection.execute(text("SELECT name, content FROM artefacts WHERE job_id = 'r1'")).one() == ("pdf", pdf)
        data = connection.execute(select(Result.data).where(Result.job_id == "r1")).scalar()
        assert data == {"summary": {"code": "P"}, "files": ["pdf"]}
        pending = dict(connection.execute(select(Job.id, Job.dispatch_pending)).all())
        assert pending == {"r1": False, "q1": True}
    command.downgrade(alembic_config(url), "0005")
    with engine.connect() as connection:
        data = connection.execute(text("SELECT data FROM results")).scalar()
        data = json.loads(data) if isinstance(data, str) else data
        assert base64.b64decode(data["files"]["pdf"]) == pdf
    engine.dispose()
