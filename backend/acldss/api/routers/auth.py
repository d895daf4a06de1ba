"""Log-in (OAuth2 password form), API keys, users."""

from __future__ import annotations

from datetime import timedelta
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, status
from fastapi.security import OAuth2PasswordRequestForm
from sqlalchemy import select

from ...config import settings
from ...db.accounts import UsernameTaken, create_user, verify_password
from ...db.models import Token, TokenKind, User, now
from ..deps import CurrentUser, SessionDep, admin
from ..schemas import ApiKeyIn, TokenOut, UserIn, UserOut
from ..security import new_token

router = APIRouter(prefix="/api/v1", tags=["auth"])


@router.post("/auth/token", response_model=TokenOut)
def login(form: Annotated[OAuth2PasswordRequestForm, Depends()], session: SessionDep):
    user = session.scalar(select(User).where(User.username == form.username))
    if user is None or not verify_password(user.password_hash, form.password):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password",
                            headers={"WWW-Authenticate": "Bearer"})
    token, digest = new_token("s")
    session.add(Token(user_id=user.id, token_hash=digest, kind=TokenKind.SESSION,
                      expires_at=now() + timedelta(hours=settings().token_hours)))
    return TokenOut(access_token=token)


@router.post("/auth/api-keys", response_model=TokenOut, status_code=201)
async def create_api_key(body: ApiKeyIn, user: CurrentUser, session: SessionDep):
    """A key for scripts, shown once; it does not expire until deleted."""
    token, digest = new_token("k")
    session.add(Token(user_id=user.id, token_hash=digest, kind=TokenKind.API_KEY, name=body.name))
    return TokenOut(access_token=token)


@router.get("/users/me", response_model=UserOut)
async def me(user: CurrentUser):
    return UserOut(id=user.id, username=user.username, role=user.role)


@router.post("/users", response_model=UserOut, status_code=201)
def post_user(body: UserIn, _: Annotated[User, Depends(admin)], session: SessionDep):
    try:
        user = create_user(session, body.username, body.password, body.role)
    except UsernameTaken as err:
        raise HTTPException(status.HTTP_409_CONFLICT, str(err)) from None
    return UserOut(id=user.id, username=user.username, role=user.role)
