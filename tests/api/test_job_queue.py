"""Jobs on the queue as the API and a worker see them (in the test's process, one worker
thread): a job past its time limit fails saying so, one user's big batch does not starve
another's job, a second user's short job finishes while the first's long ones run, and a
user's jobs are bounded.  Workers killed or racing, the database restarting and an API
that dies before enqueueing are tests/service/test_jobs.py's."""

from contextlib import contextmanager

import pytest
from acldss.db.models import Job
from in_process import in_process
from service import INJURED, PATIENT, wait_for
from sqlalchemy import select

pytestmark = pytest.mark.slow  # calibrations and 200 simulations through the queue

api = contextmanager(in_process)


def setup_patient(service):
    client = service.user("dr-k", "clinician")
    pid = client.post("/api/v1/patients", json=PATIENT).json()["id"]
    assert client.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED).status_code == 201
    return client, pid


def test_a_job_past_its_time_limit_fails_saying_so(tmp_path):
    with api(tmp_path, ACLDSS_TIME_LIMIT_CALIBRATION_S="1") as svc:
        client, pid = setup_patient(svc)
        job = wait_for(client, client.post(f"/api/v1/patients/{pid}/calibrations",
                                           json={"starts": 24}).json()["status_url"])
        assert job["status"] == "failed" and job["attempts"] == 1
        assert "time limit" in job["error"] and "ACLDSS_TIME_LIMIT_CALIBRATION_S" in job["error"]


def test_one_users_big_batch_does_not_starve_anothers_job(tmp_path):
    """200 simulations of one user queued before another user's one: with two places on the
    queue, the other user's job waits only for the jobs already on the queue and the one
    running (three), not for the 200, and finishes while most of them still wait."""
    with api(tmp_path, ACLDSS_WORKERS="1", ACLDSS_DISPATCH_AHEAD="2") as svc:
        busy, pid = setup_patient(svc)
        other = svc.user("dr-other", "clinician")
        other_pid = other.post("/api/v1/patients", json={**PATIENT, "code": "OTHER"}).json()["id"]
        generic = {"model": "generic", "forces_n": [10.0 * k for k in range(20)]}  # 20 levels: ~0.1 s a job
        batch = [busy.post(f"/api/v1/patients/{pid}/simulations", json=generic).json()["job_id"] for _ in range(200)]
        single = wait_for(other, other.post(f"/api/v1/patients/{other_pid}/simulations",
                                            json=generic).json()["status_url"])
        assert single["status"] == "succeeded"
        engine = svc.database()
        with engine.connect() as connection:
            created, finished = connection.execute(select(Job.created_at, Job.finished_at)
                                                   .where(Job.id == single["id"])).one()
            batch_done = [row.finished_at for row in connection.execute(
                select(Job.finished_at).where(Job.id.in_(batch), Job.finished_at.is_not(None)))]
        engine.dispose()
        overtaken_by = sum(created < t <= finished for t in batch_done)
        assert overtaken_by <= 3, overtaken_by  # two waiting on the queue and one running
        assert sum(t <= finished for t in batch_done) < 100  # most of the 200 were still waiting


def test_a_second_users_short_job_finishes_while_the_first_users_long_jobs_run(tmp_path):
    """With serve's defaults for one worker (two jobs on the queue, one per user), a clinician's
    Lachman finishes while another's six calibrations are still running or waiting: the order
    decides it, not their length (in the order they were sent it would finish after all six)."""
    with api(tmp_path, ACLDSS_WORKERS="1") as svc:
        busy, pid = setup_patient(svc)
        other = svc.user("dr-other", "clinician")
        other_pid = other.post("/api/v1/patients", json={**PATIENT, "code": "OTHER"}).json()["id"]
        long_jobs = [busy.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 4}).json()["status_url"]
                     for _ in range(6)]
        wait_for(busy, long_jobs[0], until=("running",))
        short = wait_for(other, other.post(f"/api/v1/patients/{other_pid}/simulations",
                                           json={"model": "generic", "forces_n": [0.0, 67.0, 134.0]}).json()["status_url"])
        assert short["status"] == "succeeded"
        unfinished = [busy.get(url).json()["status"] for url in long_jobs]
        assert sum(s in ("queued", "running") for s in unfinished) >= 4, unfinished
        for url in long_jobs:  # the rest are not this test's: cancelled, so the worker is free at once
            busy.post(url.rstrip("/") + "/cancel")


def test_a_users_jobs_are_bounded(tmp_path):
    with api(tmp_path, worker=False, ACLDSS_USER_MAX_JOBS="2") as svc:  # nothing runs: the jobs stay queued
        client, pid = setup_patient(svc)
        for seed in range(2):
            assert client.post(f"/api/v1/patients/{pid}/calibrations", json={"seed": seed}).status_code == 202
        refused = client.post(f"/api/v1/patients/{pid}/calibrations", json={"seed": 9})
        assert refused.status_code == 429 and int(refused.headers["retry-after"]) > 0
        assert "2 jobs queued or running" in refused.json()["detail"]
        batch = client.post("/api/v1/reports/batch", json={"patients": [{**PATIENT, "lachman_tests": [INJURED]}]})
        assert batch.status_code == 429
        first = client.get(f"/api/v1/patients/{pid}/calibrations").json()["items"][0]
        assert client.post(f"/api/v1/jobs/{first['job_id']}/cancel").status_code in (200, 202)
        assert client.post(f"/api/v1/patients/{pid}/calibrations", json={"seed": 9}).status_code == 202
