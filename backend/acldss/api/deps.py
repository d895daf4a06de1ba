"""Dependencies: a session per request, the current user, access to a patient, audit rows."""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Query, status
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy import bindparam, event, insert, select, update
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


@dataclass(frozen=True, slots=True)
class Caller:
    """Who sent the request, as its credential's row says: enough for access checks and
    audit rows without loading the ORM's ``User`` (routes that change the user load it)."""

    id: int
    username: str
    role: str
    token_id: int
    token_kind: str
    disabled: bool = False  # a disabled user's tokens are refused, so a caller never is


_tokens, _users = Token.__table__, User.__table__
_CREDENTIAL = (select(_users.c.id, _users.c.username, _users.c.role, _users.c.disabled, _tokens.c.id,
                      _tokens.c.kind, _tokens.c.expires_at, _tokens.c.last_used_at)
               .join(_tokens, _tokens.c.user_id == _users.c.id)
               .where(_tokens.c.token_hash == bindparam("digest"),
                      _tokens.c.kind.in_((TokenKind.SESSION, TokenKind.API_KEY))))
_TOUCH = update(_tokens).where(_tokens.c.id == bindparam("token_id")).values(last_used_at=bindparam("moment"))


async def credential(token: str | None = Depends(oauth2), session: Session = Depends(db, scope="function")) \
        -> Caller:
    """The caller of the token presented, looked up on every request, so that a logout, a
    deleted or expired key or a disabled user is refused at once by every API process.  A
    cache would need a signal shared by the processes, itself a round trip; the lookup is
    one prebuilt Core statement (the ORM's query building cost ten times the database's
    work: ARCHITECTURE.md, Service)."""
    unauthorized = HTTPException(status.HTTP_401_UNAUTHORIZED, "not logged in: send a bearer token",
                                 headers={"WWW-Authenticate": "Bearer"})
    if not token:
        raise unauthorized
    found = session.connection().execute(_CREDENTIAL, {"digest": token_hash(token)}).first()
    if found is None:
        raise unauthorized
    user_id, username, role, disabled, token_id, kind, expires_at, last_used_at = found
    moment = now()
    if disabled or (expires_at is not None and as_utc(expires_at) < moment):
        raise unauthorized
    if last_used_at is None or (moment - as_utc(last_used_at)).total_seconds() > LAST_USED_EVERY_S:
        session.connection().execute(_TOUCH, {"token_id": token_id, "moment": moment})
    return Caller(user_id, username, role, token_id, kind)


CurrentUser = Annotated[Caller, Depends(credential)]
SessionDep = Annotated[Session, Depends(db, scope="function")]


async def admin(user: CurrentUser) -> Caller:
    if user.role != Role.ADMIN:
        raise HTTPException(status.HTTP_403_FORBIDDEN, "only an admin may do this")
    return user


AUDIT_ROWS = "acldss.audit_rows"
_WRITE_AUDIT = insert(AuditEntry.__table__)


def audit(session: Session, user: Caller | User, action: str, resource: str, resource_id=None, patient_id=None) -> None:
    """Records an access; the rows go in with the transaction's commit, in one statement."""
    session.info.setdefault(AUDIT_ROWS, []).append(
        {"at": now(), "user_id": user.id, "action": action, "resource": resource,
         "resource_id": None if resource_id is None else str(resource_id), "patient_id": patient_id})


@event.listens_for(Session, "before_commit")
def _write_audit(session: Session) -> None:
    if rows := session.info.pop(AUDIT_ROWS, None):
        session.connection().execute(_WRITE_AUDIT, rows)


@event.listens_for(Session, "after_rollback")
def _drop_audit(session: Session) -> None:
    session.info.pop(AUDIT_ROWS, None)  # what was rolled back was never done


def owned_patient(session: Session, user: Caller, patient_id: int) -> Patient:
    """The patient if this user may see it; 404 otherwise, so that another clinician's
    patients do not even show that they exist."""
    patient = session.get(Patient, patient_id) if in_range(patient_id) else None
    if patient is None or not may_see(user, patient.owner_id):
        raise no_patient(patient_id)
    return patient


def may_see(user: Caller, owner_id: int) -> bool:
    return user.role == Role.ADMIN or owner_id == user.id


def no_patient(patient_id: int) -> HTTPException:
    return HTTPException(status.HTTP_404_NOT_FOUND, f"no patient {patient_id}")


MAX_ID = 2**63 - 1  # the databases' BIGINT: a larger id matches no row (and overflows SQLite's driver)


def in_range(row_id: int) -> bool:
    """Whether an id from a path can name a row; beyond it the answer is 404, never a 500."""
    return 0 < row_id <= MAX_ID


async def paging(offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
                 limit: Annotated[int, Query(ge=1, le=500)] = 50) -> tuple[int, int]:
    return offset, limit


PageDep = Annotated[tuple[int, int], Depends(paging)]
IdempotencyKey = Annotated[str | None, Header(description="the same key returns the same job instead of a new one")]


def finished_plan(session: Session, user: Caller, patient_id: int, job_id: str) -> Job:
    """The patient's finished plan job; 404 for anything else (another's, unfinished, not a plan)."""
    owned_patient(session, user, patient_id)
    job = session.get(Job, job_id)
    if job is None or job.patient_id != patient_id or job.kind != JobKind.PLAN or job.status != JobStatus.SUCCEEDED:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no finished plan {job_id} for patient {patient_id}")
    return job
