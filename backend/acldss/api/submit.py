"""Creating jobs from the API: the user's bound on jobs (429 beyond it), an idempotent
replay, the row and its outbox mark in the request's transaction, and a dispatch round
right after the commit so that the job starts at once (jobs/dispatch.py)."""

from __future__ import annotations

from fastapi import HTTPException, Response, status
from sqlalchemy.orm import Session

from ..config import settings
from ..db.models import User
from ..jobs import state
from ..jobs.queue import dispatch_soon
from .deps import audit
from .schemas import JobCreated


def within_quota(session: Session, user: User, count: int) -> None:
    """429 when ``count`` more jobs would take the user past ``ACLDSS_USER_MAX_JOBS``."""
    limit = settings().user_max_jobs
    active = state.active_jobs(session, user.id)
    if active + count > limit:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS,
                            f"you have {active} jobs queued or running and may have {limit}: wait for some to "
                            "finish, or cancel some", headers={"Retry-After": "30"})


def start_job(session: Session, user: User, kind: str, patient_id: int | None, inputs: dict, key: str | None,
              response: Response) -> JobCreated:
    """A job of ``kind`` for the patient: 429 past the user's bound, a replay of the same
    Idempotency-Key the job made before, 202 with its status URL."""
    job = state.replayed(session, user.id, key)
    created = job is None
    if created:
        within_quota(session, user, 1)
        job = state.create(session, kind, user.id, patient_id, inputs, key)
    session.flush()
    # a replay (the same Idempotency-Key) creates nothing: it reads the job made before
    audit(session, user, "create" if created else "read", f"{kind}_job", job.id, patient_id)
    session.commit()  # the job and its outbox mark in one transaction: from here it cannot be lost
    if created:
        dispatch_soon()
    url = f"/api/v1/jobs/{job.id}"
    response.headers["Location"] = url
    response.status_code = status.HTTP_202_ACCEPTED
    return JobCreated(job_id=job.id, status_url=url)
