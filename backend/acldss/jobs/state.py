"""Job state changes, each one transaction, each guarded so that two workers can never
both hold a job: a claim takes a queued job and a lease; only the lease holder may
renew, finish or fail it; a reaper returns jobs whose lease ran out to the queue.  Every
change to queued marks the job for the dispatcher (``dispatch.py``), which alone enqueues."""

from __future__ import annotations

import uuid
from datetime import timedelta

from sqlalchemy import func, insert, select, update
from sqlalchemy.orm import Session

from ..config import settings
from ..db.models import Artefact, Job, JobStatus, KneeModelRow, Result, now
from ..db.session import new_session

RETRY_BACKOFF_S = (5.0, 30.0, 120.0)


class JobLost(RuntimeError):
    """This worker no longer holds the job (its lease expired and another took it)."""


def replayed(session: Session, owner_id: int, idempotency_key: str | None) -> Job | None:
    """The job this owner made before with this idempotency key, if any."""
    if idempotency_key is None:
        return None
    return session.scalar(select(Job).where(Job.owner_id == owner_id, Job.idempotency_key == idempotency_key))


_CREATE = insert(Job.__table__)


def create(session: Session, kind: str, owner_id: int, patient_id: int | None, inputs: dict,
           idempotency_key: str | None = None, batch_id: str | None = None) -> str:
    """A queued job, marked for the dispatcher (in this transaction: the outbox); returns its
    id.  A Core insert: creating jobs is the API's busiest write, and the ORM's unit of work
    cost several times the database's."""
    job_id = uuid.uuid4().hex
    session.connection().execute(_CREATE, {
        "id": job_id, "kind": kind, "owner_id": owner_id, "patient_id": patient_id, "inputs": inputs,
        "idempotency_key": idempotency_key, "batch_id": batch_id, "status": JobStatus.QUEUED, "progress": 0.0,
        "message": "queued", "attempts": 0, "dispatch_pending": True})
    return job_id


def queue_position(session: Session, job: Job) -> int | None:
    if job.status != JobStatus.QUEUED:
        return None
    ahead = session.scalar(select(func.count()).select_from(Job).where(Job.status == JobStatus.QUEUED,
                                                                     Job.created_at < job.created_at))
    return int(ahead) + 1


def claim(job_id: str, worker_id: str) -> bool:
    lease = settings().lease_seconds
    with new_session() as session, session.begin():
        t = now()
        result = session.execute(
            update(Job).where(Job.id == job_id, Job.status == JobStatus.QUEUED,
                              (Job.not_before.is_(None)) | (Job.not_before <= t), Job.attempts < Job.max_attempts)
            .values(status=JobStatus.RUNNING, worker_id=worker_id, attempts=Job.attempts + 1, started_at=t,
                    lease_expires_at=t + timedelta(seconds=lease), message="started"))
        return result.rowcount == 1


def renew(job_id: str, worker_id: str, progress: float, message: str) -> bool:
    """Record progress and extend the lease; returns whether cancellation was asked for.
    Raises JobLost if the lease is no longer this worker's."""
    with new_session() as session, session.begin():
        t = now()
        result = session.execute(
            update(Job).where(Job.id == job_id, Job.worker_id == worker_id, Job.status == JobStatus.RUNNING)
            .values(progress=progress, message=message[:200],
                    lease_expires_at=t + timedelta(seconds=settings().lease_seconds)))
        if result.rowcount != 1:
            raise JobLost(job_id)
        return bool(session.scalar(select(Job.cancel_requested).where(Job.id == job_id)))


def succeed(job_id: str, worker_id: str, data: dict, rows: list[KneeModelRow | Artefact] = ()) -> None:
    """The result, the rows it made (model files, artefacts) and the status change, in one
    transaction."""
    with new_session() as session, session.begin():
        result = session.execute(
            update(Job).where(Job.id == job_id, Job.worker_id == worker_id, Job.status == JobStatus.RUNNING)
            .values(status=JobStatus.SUCCEEDED, progress=1.0, message="done", finished_at=now(), lease_expires_at=None))
        if result.rowcount != 1:
            raise JobLost(job_id)
        session.add(Result(job_id=job_id, data=data))
        for row in rows:
            row.job_id = job_id
            session.add(row)


def finish_unsuccessfully(job_id: str, worker_id: str, status: str, error: str, retry: bool) -> float | None:
    """Fail or cancel; a transient failure with attempts left goes back to the queue after
    a backoff, whose length is returned."""
    with new_session() as session, session.begin():
        job = session.get(Job, job_id, with_for_update=True)
        if job is None or job.worker_id != worker_id or job.status != JobStatus.RUNNING:
            raise JobLost(job_id)
        if retry and job.attempts < job.max_attempts:
            delay = RETRY_BACKOFF_S[min(job.attempts - 1, len(RETRY_BACKOFF_S) - 1)]
            job.status, job.worker_id, job.lease_expires_at = JobStatus.QUEUED, None, None
            job.not_before, job.error = now() + timedelta(seconds=delay), error
            job.dispatch_pending = True  # the dispatcher sends it when not_before has passed
            job.message = f"attempt {job.attempts} failed; retrying in {delay:g} s"
            return delay
        job.status, job.error, job.finished_at, job.lease_expires_at = status, error, now(), None
        job.message = status
        return None


def request_cancel(session: Session, job: Job) -> None:
    """A queued job is cancelled at once; a running one when its worker next reports."""
    if job.status == JobStatus.QUEUED:
        job.status, job.message, job.finished_at = JobStatus.CANCELLED, "cancelled", now()
    elif job.status == JobStatus.RUNNING:
        job.cancel_requested = True
        job.message = "cancelling"


def active_jobs(session: Session, owner_id: int) -> int:
    """A user's jobs queued or running (``ACLDSS_USER_MAX_JOBS`` bounds them)."""
    return int(session.scalar(select(func.count()).select_from(Job).where(
        Job.owner_id == owner_id, Job.status.in_((JobStatus.QUEUED, JobStatus.RUNNING)))))


def reap() -> int:
    """Jobs whose worker vanished (lease expired) back to the outbox, or failed if they have
    used their attempts; returns how many go again."""
    with new_session() as session, session.begin():
        t = now()
        expired = session.scalars(select(Job).where(Job.status == JobStatus.RUNNING, Job.lease_expires_at < t)
                                  .with_for_update(skip_locked=True)).all()
        again = 0
        for job in expired:
            job.worker_id, job.lease_expires_at = None, None
            if job.attempts >= job.max_attempts:
                job.status, job.finished_at = JobStatus.FAILED, t
                job.error = f"the worker running it was lost {job.attempts} times"
            else:
                job.status, job.message = JobStatus.QUEUED, "re-queued: its worker stopped answering"
                job.dispatch_pending = True
                again += 1
        return again
