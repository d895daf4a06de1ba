"""Dependencies: a session per request, the current user, access to a patient, audit rows."""

from __future__ import annotations

import time
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, status
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy import select
from sqlalchemy.orm import Session

from ..db.models import AuditEntry, Patient, Role, Token, TokenKind, User, as_utc, now
from ..db.session import new_session
from .security import token_hash

oauth2 = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token", auto_error=False)


async def db() -> AsyncIterator[Session]:
    session = new_session()
    try:
        yield session
        session.commit()
    except Exception:
        session.rollback()
        raise
    finally:
        session.close()


# token hash -> (user, token expiry, when cached): saves the two lookups per request; a
# deleted user or token stops working within TOKEN_CACHE_S
TOKEN_CACHE_S = 30.0
_tokens: dict[str, tuple[User, object, float]] = {}


async def current_user(token: str | None = Depends(oauth2), session: Session = Depends(db)) -> User:
    unauthorized = HTTPException(status.HTTP_401_UNAUTHORIZED, "not logged in: send a bearer token",
                                 headers={"WWW-Authenticate": "Bearer"})
    if not token:
        raise unauthorized
    digest = token_hash(token)
    cached = _tokens.get(digest)
    if cached is None or time.monotonic() - cached[2] > TOKEN_CACHE_S:
        row = session.scalar(select(Token).where(Token.token_hash == digest,
                                                 Token.kind.in_((TokenKind.SESSION, TokenKind.API_KEY))))
        user = None if row is None else session.get(User, row.user_id)
        if user is None:
            raise unauthorized
        session.expunge(user)
        cached = _tokens[digest] = (user, as_utc(row.expires_at), time.monotonic())
    user, expires_at, _ = cached
    if expires_at is not None and expires_at < now():
        _tokens.pop(digest, None)
        raise unauthorized
    return user


SessionDep = Annotated[Session, Depends(db)]
CurrentUser = Annotated[User, Depends(current_user)]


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
    patient = session.get(Patient, patient_id)
    if patient is None or (user.role != Role.ADMIN and patient.owner_id != user.id):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no patient {patient_id}")
    return patient


async def paging(offset: int = 0, limit: int = 50) -> tuple[int, int]:
    if offset < 0 or not 1 <= limit <= 500:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_ENTITY,
                            [{"loc": ["query", "limit" if offset >= 0 else "offset"],
                              "msg": "offset must be >= 0 and limit 1-500", "type": "value_error"}])
    return offset, limit


PageDep = Annotated[tuple[int, int], Depends(paging)]
IdempotencyKey = Annotated[str | None, Header(description="the same key returns the same job instead of a new one")]
