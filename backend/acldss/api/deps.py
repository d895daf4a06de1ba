"""Dependencies: a session per request, the current user, access to a patient, audit rows
(refusals' among them, written apart from the request's transaction)."""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Query, Request, status
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy import bindparam, event, insert, null, select, update
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection

from ..config import settings
from ..db.models import (
    AuditEntry,
    ExamTestRow,
    Job,
    JobKind,
    JobStatus,
    KneeModelRow,
    Outcome,
    Patient,
    Role,
    Token,
    TokenKind,
    User,
    as_utc,
    now,
)
from ..db.session import new_session
from .security import token_hash

oauth2 = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token", auto_error=False)


async def db(request: Request) -> AsyncIterator[Session]:
    """A session per request, committed when the handler returns and before the answer is
    sent (``scope="function"`` where it is depended on): a client told "done" finds the
    rows, the audit entry and the token's last use written, and a failed commit is the
    request's error, not a silent loss after a success.  The request's refusals are audited
    after its transaction ends, in one of their own (``audit_refusal``), and so is a 404
    that hid another's object (``_foreign``)."""
    session = new_session()
    try:
        yield session
        session.commit()
    except Exception as err:
        session.rollback()
        caller = session.info.get(CALLER)
        if isinstance(err, HTTPException) and err.status_code == 404 and caller is not None:
            if (found := _foreign(session, caller, request.path_params)) is not None:
                audit_refusal(session, caller.id, ACTIONS.get(request.method, "read"), *found)
        raise
    finally:
        refusals = session.info.pop(REFUSALS, None)
        session.close()
        if refusals:
            audit_apart([{**row, "address": client_address(request)} for row in refusals])


LAST_USED_EVERY_S = 60  # a token's last use is recorded to the minute: one write a minute, not one a request


def touch_every_s() -> float:
    """How stale a token's recorded last use may get: a minute, or less where the idle
    time-out is short, so that a token in use is never taken for an idle one."""
    return min(LAST_USED_EVERY_S, settings().session_idle_minutes * 6)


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


CALLER = "acldss.caller"  # the request's Caller, in its session's info
_tokens, _users = Token.__table__, User.__table__
_CREDENTIAL = (select(_users.c.id, _users.c.username, _users.c.role, _users.c.disabled, _tokens.c.id,
                      _tokens.c.kind, _tokens.c.expires_at, _tokens.c.last_used_at, _tokens.c.created_at)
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
    work: ARCHITECTURE.md, Service).  A log-in's token unused for ACLDSS_SESSION_IDLE_MINUTES
    is refused too (a forgotten open session); an API key is a script's, and is not."""
    unauthorized = HTTPException(status.HTTP_401_UNAUTHORIZED, "not logged in: send a bearer token",
                                 headers={"WWW-Authenticate": "Bearer"})
    if not token:
        raise unauthorized
    found = session.connection().execute(_CREDENTIAL, {"digest": token_hash(token)}).first()
    if found is None:
        raise unauthorized
    user_id, username, role, disabled, token_id, kind, expires_at, last_used_at, created_at = found
    moment = now()
    if disabled or (expires_at is not None and as_utc(expires_at) < moment):
        raise unauthorized
    unused_s = (moment - as_utc(last_used_at or created_at)).total_seconds()
    if kind == TokenKind.SESSION and unused_s > settings().session_idle_minutes * 60:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "not logged in: this log-in was unused too long",
                            headers={"WWW-Authenticate": "Bearer"})
    if last_used_at is None or unused_s > touch_every_s():
        session.connection().execute(_TOUCH, {"token_id": token_id, "moment": moment})
    caller = session.info[CALLER] = Caller(user_id, username, role, token_id, kind)
    return caller


def token_owner(token, session: Session) -> int | None:
    """The id of the user a token belongs to, if it is one of ours (valid or not): who a
    refusal is audited against."""
    if not isinstance(token, str):
        return None
    found = session.connection().execute(_CREDENTIAL, {"digest": token_hash(token)}).first()
    return None if found is None else found[0]


CurrentUser = Annotated[Caller, Depends(credential)]
SessionDep = Annotated[Session, Depends(db, scope="function")]


def admin_of(resource: str):
    """A dependency: the caller if an admin; a clinician's try at ``resource`` is refused
    (403) and audited as a refusal of that resource."""

    async def admin_only(user: CurrentUser, request: Request, session: SessionDep) -> Caller:
        if user.role != Role.ADMIN:
            audit_refusal(session, user.id, ACTIONS.get(request.method, "read"), resource,
                          request.path_params.get("user_id"))
            raise HTTPException(status.HTTP_403_FORBIDDEN, "only an admin may do this")
        return user

    return admin_only


admin = admin_of("user")


AUDIT_ROWS, REFUSALS = "acldss.audit_rows", "acldss.refusals"
_WRITE_AUDIT = insert(AuditEntry.__table__)
ACTIONS = {"GET": "read", "HEAD": "read", "POST": "create", "PUT": "update", "PATCH": "update", "DELETE": "delete"}


def client_address(connection: HTTPConnection) -> str:
    """The client's address: the reverse proxy's X-Forwarded-For only where it is trusted
    (ACLDSS_TRUSTED_PROXIES: cli.serve's uvicorn), else the connection's own."""
    return connection.client.host[:64] if connection.client else ""


def audit_row(user_id: int | None, action: str, resource: str, resource_id=None, patient_id=None, *, outcome: str,
              username: str | None = None, address: str | None = None) -> dict:
    """An audit row written apart from a request's transaction (``audit_apart``): a refusal,
    or a viewer link's use."""
    return {"at": now(), "user_id": user_id, "action": action, "resource": resource,
            "resource_id": None if resource_id is None else str(resource_id)[:64], "patient_id": patient_id,
            "outcome": outcome, "username": None if username is None else username[:64], "address": address}


def audit_refusal(session: Session, user_id: int | None, action: str, resource: str, resource_id=None,
                  patient_id=None, *, outcome: str = Outcome.DENIED, username: str | None = None) -> None:
    """A refusal to audit once the request's transaction has ended, committed or rolled back:
    ``db`` writes it in a transaction of its own, with the client's address (written at once,
    it would wait on SQLite for the request's own write lock)."""
    session.info.setdefault(REFUSALS, []).append(
        audit_row(user_id, action, resource, resource_id, patient_id, outcome=outcome, username=username))


def audit_apart(rows: list[dict]) -> None:
    """Audit rows (``audit_row``'s) in a transaction of their own, committed at once: they
    outlive whatever the request does after."""
    with new_session() as session, session.begin():
        session.connection().execute(_WRITE_AUDIT, rows)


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


_patients, _jobs, _tests, _models = Patient.__table__, Job.__table__, ExamTestRow.__table__, KneeModelRow.__table__


def _foreign(session: Session, caller: Caller, params: dict) -> tuple[str, str, int | None] | None:
    """What a request's path names that exists but is another's, as (resource, id, patient
    id): the 404 that hid it was an authorisation failure.  None when each named object is
    the caller's or does not exist (a mistyped id is not an attack)."""
    def row_id(name: str) -> int | None:
        value = params.get(name, "")
        return int(value) if value.isdigit() and in_range(int(value)) else None

    checks = []
    if (key := row_id("key_id")) is not None:  # API keys are their user's alone, even to an admin
        checks.append(("api_key", key, select(_tokens.c.user_id, null()).where(_tokens.c.id == key,
                                                                             _tokens.c.kind == TokenKind.API_KEY)))
    if caller.role != Role.ADMIN:
        if (patient := row_id("patient_id")) is not None:
            checks.append(("patient", patient, select(_patients.c.owner_id, _patients.c.id)
                           .where(_patients.c.id == patient)))
        if job := params.get("job_id"):
            checks.append(("job", job, select(_jobs.c.owner_id, _jobs.c.patient_id).where(_jobs.c.id == job)))
        if (test := row_id("test_id")) is not None:
            checks.append(("exam_test", test, select(_patients.c.owner_id, _patients.c.id)
                           .join(_tests, _tests.c.patient_id == _patients.c.id).where(_tests.c.id == test)))
        if batch := params.get("batch_id"):
            checks.append(("report_batch", batch, select(_jobs.c.owner_id, null()).where(_jobs.c.batch_id == batch)))
        if content_hash := params.get("content_hash"):
            checks.append(("model", content_hash, select(_patients.c.owner_id, _patients.c.id)
                           .join(_models, _models.c.patient_id == _patients.c.id)
                           .where(_models.c.content_hash == content_hash)))
    for resource, object_id, query in checks:
        found = session.connection().execute(query.limit(1)).first()
        if found is not None and found[0] != caller.id:
            return resource, str(object_id), found[1]
    return None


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
