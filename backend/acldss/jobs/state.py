"""Job state changes, each one transaction, each guarded so that two workers can never
both hold a job: a claim takes a queued job and a lease; only the lease holder may
renew, finish or fail it; a reaper returns jobs whose lease ran out to the queue."""

from __future__ import annotations

import uuid
from datetime import timedelta

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from ..config import settings
from ..db.models import Job, JobStatus, KneeModelRow, Result, now
from ..db.session import new_session

RETRY_BACKOFF_S = (5.0, 30.0, 120.0)


class JobLost(RuntimeError):
    """This worker no longer holds the job (its lease expired and another took it)."""


def create(session: Session, kind: str, owner_id: int, patient_id: int | None, inputs: dict,
           idempotency_key: str | None = None) -> tuple[Job, bool]:
    """A queued job, or the existing job for this owner's idempotency key; (job, created)."""
    if idempotency_key is not None:
        existing = session.scalar(select(Job).where(Job.owner_id == owner_id,
                                                    Job.idempotency_key == idempotency_key))
        if existing is not None:
            return existing, False
    job = Job(id=uuid.uuid4().hex, kind=kind, owner_id=owner_id, patient_id=patient_id, inputs=inputs,
              idempotency_key=idempotency_key, status=JobStatus.QUEUED, progress=0.0, message="queued", attempts=0)
    session.add(job)
    return job, True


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


def succeed(job_id: str, worker_id: str, data: dict, models: list[KneeModelRow] = ()) -> None:
    """The result, its model files and the status change, in one transaction."""
    with new_session() as session, session.begin():
        result = session.execute(
            update(Job).where(Job.id == job_id, Job.worker_id == worker_id, Job.status == JobStatus.RUNNING)
            .values(status=JobStatus.SUCCEEDED, progress=1.0, message="done", finished_at=now(), lease_expires_at=None))
        if result.rowcount != 1:
            raise JobLost(job_id)
        session.add(Result(job_id=job_id, data=data))
        for model in models:
            model.job_id = job_id
            session.add(model)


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


def reap() -> list[str]:
    """Jobs whose worker vanished (lease expired) back to the queue, or failed if they have
    used their attempts; returns the ids to enqueue again."""
    with new_session() as session, session.begin():
        t = now()
        expired = session.scalars(select(Job).where(Job.status == JobStatus.RUNNING, Job.lease_expires_at < t)
                                  .with_for_update(skip_locked=True)).all()
        again = []
        for job in expired:
            job.worker_id, job.lease_expires_at = None, None
            if job.attempts >= job.max_attempts:
                job.status, job.finished_at = JobStatus.FAILED, t
                job.error = f"the worker running it was lost {job.attempts} times"
            else:
                job.status, job.message = JobStatus.QUEUED, "re-queued: its worker stopped answering"
                again.append(job.id)
        return again
