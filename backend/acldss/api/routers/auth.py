"""Log-in (OAuth2 password form), API keys, users."""

from __future__ import annotations

from datetime import timedelta

from fastapi import APIRouter, Depends, HTTPException, status
from fastapi.security import OAuth2PasswordRequestForm
from sqlalchemy import select
from sqlalchemy.orm import Session

from ...config import settings
from ...db.models import Token, User, now
from ..deps import admin, current_user, db
from ..schemas import ApiKeyIn, TokenOut, UserIn, UserOut
from ..security import hash_password, new_token, verify_password

router = APIRouter(prefix="/api/v1", tags=["auth"])


@router.post("/auth/token", response_model=TokenOut)
def login(form: OAuth2PasswordRequestForm = Depends(), session: Session = Depends(db)):
    user = session.scalar(select(User).where(User.username == form.username))
    if user is None or not verify_password(user.password_hash, form.password):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password",
                            headers={"WWW-Authenticate": "Bearer"})
    token, digest = new_token("s")
    session.add(Token(user_id=user.id, token_hash=digest, kind="session",
                      expires_at=now() + timedelta(hours=settings().token_hours)))
    return TokenOut(access_token=token)


@router.post("/auth/api-keys", response_model=TokenOut, status_code=201)
async def create_api_key(body: ApiKeyIn, user: User = Depends(current_user), session: Session = Depends(db)):
    """A key for scripts, shown once; it does not expire until deleted."""
    token, digest = new_token("k")
    session.add(Token(user_id=user.id, token_hash=digest, kind="api_key", name=body.name))
    return TokenOut(access_token=token)


@router.get("/users/me", response_model=UserOut)
async def me(user: User = Depends(current_user)):
    return UserOut(id=user.id, username=user.username, role=user.role)


@router.post("/users", response_model=UserOut, status_code=201)
def create_user(body: UserIn, _: User = Depends(admin), session: Session = Depends(db)):
    if session.scalar(select(User).where(User.username == body.username)) is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"username {body.username!r} is taken")
    user = User(username=body.username, password_hash=hash_password(body.password), role=body.role)
    session.add(user)
    session.flush()
    return UserOut(id=user.id, username=user.username, role=user.role)
