"""Jobs under failure: a killed worker, two workers racing, the database restarting;
and the migrations against the models."""

import subprocess
import time

import httpx
import pytest
from acldss.db.migrate import alembic_config, upgrade
from acldss.db.models import Base, Job, Result
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from service import INJURED, PATIENT, POSTGRES_URL, Service, environment, free_port, reset_postgres, reset_redis, wait_for
from sqlalchemy import create_engine, func, select, text


def database(service: Service):
    return create_engine(service.env.get("ACLDSS_DATABASE_URL")
                         or f"sqlite:///{service.env['ACLDSS_DATA_DIR']}/acldss.db")


@pytest.fixture
def bare(tmp_path):
    """A server without workers (each test starts its own), a 2 s lease."""
    svc = Service(environment(tmp_path, "sqlite", ACLDSS_LEASE_SECONDS="2"), free_port())
    svc.serve(workers=0)
    yield svc
    svc.stop()


def setup_patient(service: Service):
    client = service.user("dr-k", "clinician")
    pid = client.post("/api/v1/patients", json=PATIENT).json()["id"]
    assert client.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED).status_code == 201
    return client, pid


def test_a_killed_worker_loses_no_job(bare):
    client, pid = setup_patient(bare)
    # 24 starts: several seconds of work, so the kill lands mid-calibration on a fast engine too
    job_url = client.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 24}).json()["status_url"]
    first = bare.start("worker", "--workers", "1")
    running = wait_for(client, job_url, until=("running",))
    time.sleep(1.0)
    bare.kill(first)  # SIGKILL, mid-calibration
    assert client.get(job_url).json()["status"] == "running"  # its lease has not run out yet
    bare.start("worker", "--workers", "1")
    job = wait_for(client, job_url)
    assert job["status"] == "succeeded" and job["attempts"] == running["attempts"] + 1
    engine = database(bare)
    with engine.connect() as connection:
        assert connection.scalar(select(func.count()).select_from(Result).where(Result.job_id == job["id"])) == 1
    engine.dispose()


def test_two_workers_never_run_a_job_twice(bare):
    client, pid = setup_patient(bare)
    # calibrations, not single simulations: each takes long enough that the first worker cannot
    # drain the queue before the second has started
    urls = [client.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 4, "seed": i}).json()["status_url"]
            for i in range(16)]
    bare.start("worker", "--workers", "1")
    bare.start("worker", "--workers", "1")
    jobs = [wait_for(client, url) for url in urls]
    assert all(j["status"] == "succeeded" for j in jobs)
    assert all(j["attempts"] == 1 for j in jobs)  # every claim is an execution: one each
    engine = database(bare)
    with engine.connect() as connection:
        assert connection.scalar(select(func.count()).select_from(Result)) == 16
        workers = connection.scalars(select(Job.worker_id)).all()
    engine.dispose()
    assert len({w.rsplit(":", 1)[0] for w in workers}) == 2  # both workers took jobs


def test_postgres_restart_gives_503_then_recovers(tmp_path):
    reset_postgres()
    reset_redis()
    svc = Service(environment(tmp_path, "postgresql"), free_port())
    svc.serve(workers=0)
    try:
        client, pid = setup_patient(svc)
        cluster = subprocess.run(["ls", "/etc/postgresql"], capture_output=True, text=True).stdout.split()[0]
        control = ["pg_ctlcluster", "--skip-systemctl-redirect", cluster, "main"]
        subprocess.run([*control, "stop", "-m", "fast"], check=True)
        try:
            down = client.get(f"/api/v1/patients/{pid}")
            created = client.post("/api/v1/patients", json={**PATIENT, "code": "DURING-OUTAGE"})
            assert down.status_code == 503 and created.status_code == 503
            assert httpx.get(f"{svc.url}/readyz").status_code == 503
        finally:
            subprocess.run([*control, "start"], check=True)
        deadline = time.monotonic() + 30
        while client.get(f"/api/v1/patients/{pid}").status_code != 200 and time.monotonic() < deadline:
            time.sleep(0.5)
        assert client.get(f"/api/v1/patients/{pid}").status_code == 200
        codes = [p["code"] for p in client.get("/api/v1/patients").json()["items"]]
        assert codes == [PATIENT["code"]]  # nothing half-written during the outage
        assert client.post("/api/v1/patients", json={**PATIENT, "code": "AFTER"}).status_code == 201
    finally:
        svc.stop()


@pytest.mark.parametrize("url", ["sqlite", POSTGRES_URL])
def test_migrations_build_exactly_the_models(url, tmp_path):
    if url == "sqlite":
        url = f"sqlite:///{tmp_path / 'm.db'}"
    else:
        reset_postgres()
    upgrade(url)
    engine = create_engine(url)
    with engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
        head = ScriptDirectory.from_config(alembic_config(url)).get_current_head()
        assert connection.scalar(text("SELECT version_num FROM alembic_version")) == head
    engine.dispose()
    assert differences == []
