"""Dependencies: a session per request, the current user, access to a patient, audit rows."""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Query, status
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy import select
from sqlalchemy.orm import Session

from ..db.models import AuditEntry, Job, JobKind, JobStatus, Patient, Role, Token, TokenKind, User, as_utc, now
from ..db.session import new_session
from .security import token_hash

oauth2 = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token", auto_error=False)


async def db() -> AsyncIterator[Session]:
    """A session per request, committed when the handler returns and before the answer is
    sent (``scope="function"`` where it is depended on): a client told "done" finds the
    rows, the audit entry and the token's last use written, and a failed commit is the
    request's error, not a silent loss after a success."""
    session = new_session()
    try:
        yield session
        session.commit()
    except Exception:
        session.rollback()
        raise
    finally:
        session.close()


LAST_USED_EVERY_S = 60  # a token's last use is recorded to the minute: one write a minute, not one a request


async def credential(token: str | None = Depends(oauth2), session: Session = Depends(db, scope="function")) \
        -> tuple[User, Token]:
    """The user and the token presented, looked up on every request (one indexed join, no
    cache), so that a logout, a deleted key or a disabled user is refused at once by every
    API process."""
    unauthorized = HTTPException(status.HTTP_401_UNAUTHORIZED, "not logged in: send a bearer token",
                                 headers={"WWW-Authenticate": "Bearer"})
    if not token:
        raise unauthorized
    found = session.execute(select(User, Token).join(Token, Token.user_id == User.id)
                            .where(Token.token_hash == token_hash(token),
                                   Token.kind.in_((TokenKind.SESSION, TokenKind.API_KEY)))).first()
    if found is None:
        raise unauthorized
    user, row = found
    moment = now()
    if user.disabled or (row.expires_at is not None and as_utc(row.expires_at) < moment):
        raise unauthorized
    if row.last_used_at is None or (moment - as_utc(row.last_used_at)).total_seconds() > LAST_USED_EVERY_S:
        row.last_used_at = moment
    return user, row


async def current_user(found: tuple[User, Token] = Depends(credential)) -> User:
    return found[0]


SessionDep = Annotated[Session, Depends(db, scope="function")]
CurrentUser = Annotated[User, Depends(current_user)]
Presented = Annotated[tuple[User, Token], Depends(credential)]


async def admin(user: CurrentUser) -> User:
    if user.role != Role.ADMIN:
        raise HTTPException(status.HTTP_403_FORBIDDEN, "only an admin may do this")
    return user


def audit(session: Session, user: User, action: str, resource: str, resource_id=None, patient_id=None) -> None:
    session.add(AuditEntry(user_id=user.id, action=action, resource=resource,
                           resource_id=None if resource_id is None else str(resource_id), patient_id=patient_id))


def owned_patient(session: Session, user: User, patient_id: int) -> Patient:
    """The patient if this user may see it; 404 otherwise, so that another clinician's
    patients do not even show that they exist."""
    patient = session.get(Patient, patient_id) if in_range(patient_id) else None
    if patient is None or (user.role != Role.ADMIN and patient.owner_id != user.id):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no patient {patient_id}")
    return patient


MAX_ID = 2**63 - 1  # the databases' BIGINT: a larger id matches no row (and overflows SQLite's driver)


def in_range(row_id: int) -> bool:
    """Whether an id from a path can name a row; beyond it the answer is 404, never a 500."""
    return 0 < row_id <= MAX_ID


async def paging(offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
                 limit: Annotated[int, Query(ge=1, le=500)] = 50) -> tuple[int, int]:
    return offset, limit


PageDep = Annotated[tuple[int, int], Depends(paging)]
IdempotencyKey = Annotated[str | None, Header(description="the same key returns the same job instead of a new one")]


def finished_plan(session: Session, user: User, patient_id: int, job_id: str) -> Job:
    """The patient's finished plan job; 404 for anything else (another's, unfinished, not a plan)."""
    owned_patient(session, user, patient_id)
    job = session.get(Job, job_id)
    if job is None or job.patient_id != patient_id or job.kind != JobKind.PLAN or job.status != JobStatus.SUCCEEDED:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no finished plan {job_id} for patient {patient_id}")
    return job
