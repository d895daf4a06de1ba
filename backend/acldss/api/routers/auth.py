"""Log-in (OAuth2 password form), log-out, API keys, users and their passwords."""

from __future__ import annotations

from datetime import timedelta
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, Response, status
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from fastapi.security import OAuth2PasswordRequestForm
from sqlalchemy import delete, func, select, update

from ...config import settings
from ...db.accounts import UsernameTaken, create_user, hash_password, verify_login, verify_password
from ...db.models import Outcome, Token, TokenKind, User, now
from ..deps import (
    Caller,
    CurrentUser,
    PageDep,
    SessionDep,
    admin,
    audit,
    audit_refusal,
    client_address,
    in_range,
)
from ..schemas import (
    ApiKeyCreated,
    ApiKeyIn,
    ApiKeyOut,
    Page,
    PasswordChange,
    PasswordChangeAtLogin,
    TokenOut,
    UserIn,
    UserOut,
    UserPatch,
    errors,
)
from ..security import new_token
from ..throttle import TooManyAttempts, begin_attempt, failed, succeeded


class NoEcho(APIRoute):
    """A route whose 422 never repeats what was sent: these bodies carry passwords, and
    pydantic's ``input`` would echo one (a too-short new password, or the whole body when a
    field is missing)."""

    def get_route_handler(self):
        handler = super().get_route_handler()

        async def without_inputs(request: Request) -> Response:
            try:
                return await handler(request)
            except RequestValidationError as err:
                raise RequestValidationError([{k: v for k, v in e.items() if k != "input"} for e in err.errors()]
                                             ) from None

        return without_inputs


router = APIRouter(prefix="/api/v1", tags=["auth"], route_class=NoEcho)


def user_out(user: User) -> UserOut:
    return UserOut(id=user.id, username=user.username, role=user.role, disabled=user.disabled,
                   must_change_password=user.must_change_password, created_at=user.created_at)


def too_many(err: TooManyAttempts) -> HTTPException:
    return HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, str(err), headers={"Retry-After": str(err.wait_s)})


MUST_CHANGE = ("your password must be changed before you log in: POST /api/v1/auth/password-change with your "
               "username, current password and a new one")


def _log_in(session, user: User) -> TokenOut:
    """A new log-in's token for ``user`` (its row and audit entry in ``session``)."""
    token, digest = new_token("s")
    row = Token(user_id=user.id, token_hash=digest, kind=TokenKind.SESSION,
                expires_at=now() + timedelta(hours=settings().token_hours))
    session.add(row)
    session.flush()
    audit(session, user, "create", "session", row.id)
    return TokenOut(access_token=token)


def _end_log_ins(session, user_id: int, keep_token_id: int | None = None) -> None:
    """Ends the user's log-ins (but ``keep_token_id``'s) and every viewer link they made;
    API keys stay."""
    ended = delete(Token).where(Token.user_id == user_id, Token.kind == TokenKind.SESSION)
    session.execute(ended if keep_token_id is None else ended.where(Token.id != keep_token_id))
    session.execute(update(Token).where(Token.user_id == user_id, Token.kind == TokenKind.VIEWER)
                    .values(parent_id=None))


@router.post("/auth/token", response_model=TokenOut, responses=errors(401, 403, 429))
def login(form: Annotated[OAuth2PasswordRequestForm, Depends()], request: Request, session: SessionDep):
    """A bearer token for ACLDSS_TOKEN_HOURS.  Failures are throttled per username (growing
    delays) and per client address (api/throttle.py: 429 with Retry-After); each failure and
    each throttled try is audited.  A user whose password an admin requires changed is
    refused (403) with the right password too, until they change it
    (``/auth/password-change``)."""
    address = client_address(request)
    try:
        attempt = begin_attempt(form.username, address)
    except TooManyAttempts as err:
        named = session.scalar(select(User.id).where(User.username == form.username))
        audit_refusal(session, named, "create", "session", outcome=Outcome.THROTTLED, username=form.username)
        raise too_many(err) from None
    user = session.scalar(select(User).where(User.username == form.username))
    if not verify_login(user, form.password) or user.disabled:
        failed(attempt)
        audit_refusal(session, user.id if user else None, "create", "session", outcome=Outcome.FAILED, username=form.username)
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password",
                            headers={"WWW-Authenticate": "Bearer"})
    succeeded(attempt, form.username, address)
    if user.must_change_password:
        audit_refusal(session, user.id, "create", "session", username=form.username)
        raise HTTPException(status.HTTP_403_FORBIDDEN, MUST_CHANGE)
    return _log_in(session, user)


@router.post("/auth/password-change", response_model=TokenOut, responses=errors(401, 429))
def change_password_at_login(body: PasswordChangeAtLogin, request: Request, session: SessionDep):
    """A new password chosen with the username and current password instead of a token,
    and a log-in with it: the way in for a user whose password an admin requires changed
    (any user may use it).  Throttled and audited as a log-in is; the user's other log-ins
    and their viewer links end."""
    address = client_address(request)
    try:
        attempt = begin_attempt(body.username, address)
    except TooManyAttempts as err:
        named = session.scalar(select(User.id).where(User.username == body.username))
        audit_refusal(session, named, "update", "password", named, outcome=Outcome.THROTTLED, username=body.username)
        raise too_many(err) from None
    user = session.scalar(select(User).where(User.username == body.username))
    if not verify_login(user, body.current_password) or user.disabled:
        failed(attempt)
        audit_refusal(session, user.id if user else None, "update", "password", user.id if user else None,
                      outcome=Outcome.FAILED, username=body.username)
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password")
    succeeded(attempt, body.username, address)
    user.password_hash = hash_password(body.new_password)
    user.must_change_password = False
    _end_log_ins(session, user.id)
    audit(session, user, "update", "password", user.id)
    return _log_in(session, user)


@router.post("/auth/logout", status_code=204)
async def logout(caller: CurrentUser, session: SessionDep):
    """Revokes the token this request carries (a log-in or an API key): it stops working at
    once, and so do the viewer links made with it (their parent_id cleared by the database)."""
    audit(session, caller, "delete", "session" if caller.token_kind == TokenKind.SESSION else "api_key",
          caller.token_id)
    session.execute(delete(Token).where(Token.id == caller.token_id))
    return Response(status_code=204)


@router.post("/auth/api-keys", response_model=ApiKeyCreated, status_code=201)
async def create_api_key(body: ApiKeyIn, user: CurrentUser, session: SessionDep):
    """A key for scripts, shown once; it expires after ACLDSS_API_KEY_DAYS (default 90)."""
    token, digest = new_token("k")
    row = Token(user_id=user.id, token_hash=digest, kind=TokenKind.API_KEY, name=body.name,
                expires_at=now() + timedelta(days=settings().api_key_days))
    session.add(row)
    session.flush()
    audit(session, user, "create", "api_key", row.id)
    return ApiKeyCreated(access_token=token, id=row.id, name=body.name, expires_at=row.expires_at)


def _keys(user: Caller):
    return select(Token).where(Token.user_id == user.id, Token.kind == TokenKind.API_KEY)


@router.get("/auth/api-keys", response_model=list[ApiKeyOut])
async def list_api_keys(user: CurrentUser, session: SessionDep):
    """Your API keys (never the keys themselves), oldest first."""
    audit(session, user, "read", "api_keys")
    return [ApiKeyOut(id=k.id, name=k.name, created_at=k.created_at, last_used_at=k.last_used_at,
                      expires_at=k.expires_at) for k in session.scalars(_keys(user).order_by(Token.id))]


@router.delete("/auth/api-keys/{key_id}", status_code=204, responses=errors(404))
async def delete_api_key(key_id: int, user: CurrentUser, session: SessionDep):
    key = session.scalar(_keys(user).where(Token.id == key_id)) if in_range(key_id) else None
    if key is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"you have no API key {key_id}")
    audit(session, user, "delete", "api_key", key.id)
    session.delete(key)
    return Response(status_code=204)


@router.get("/users/me", response_model=UserOut)
async def me(user: CurrentUser, session: SessionDep):
    audit(session, user, "read", "user", user.id)
    return user_out(session.get(User, user.id))


@router.post("/users/me/password", status_code=204, responses=errors(403, 429))
def change_password(body: PasswordChange, caller: CurrentUser, request: Request, session: SessionDep):
    """A new password; your other log-ins and every viewer link of yours end (API keys stay:
    delete them if they leaked).  The current password is checked as a log-in is, on the
    same throttle (a stolen token must not be a way to guess the password)."""
    address = client_address(request)
    session.commit()  # the credential's last-use write: on SQLite the throttle's transaction would wait for it
    try:
        attempt = begin_attempt(caller.username, address)
    except TooManyAttempts as err:
        audit_refusal(session, caller.id, "update", "password", caller.id, outcome=Outcome.THROTTLED)
        raise too_many(err) from None
    user = session.get(User, caller.id)
    if not verify_password(user.password_hash, body.current_password):
        failed(attempt)
        audit_refusal(session, caller.id, "update", "password", caller.id, outcome=Outcome.FAILED)
        raise HTTPException(status.HTTP_403_FORBIDDEN, "the current password is wrong")
    succeeded(attempt, caller.username, address)
    user.password_hash = hash_password(body.new_password)
    user.must_change_password = False
    _end_log_ins(session, user.id, keep_token_id=caller.token_id)
    audit(session, user, "update", "password", user.id)
    return Response(status_code=204)


@router.get("/users", response_model=Page[UserOut], responses=errors(403))
def list_users(acting: Annotated[Caller, Depends(admin)], session: SessionDep, page: PageDep):
    """Every account, by username (admins only)."""
    offset, limit = page
    total = session.scalar(select(func.count()).select_from(User))
    users = session.scalars(select(User).order_by(User.username).offset(offset).limit(limit))
    audit(session, acting, "read", "users")
    return Page(items=[user_out(u) for u in users], total=total, offset=offset, limit=limit)


@router.post("/users", response_model=UserOut, status_code=201, responses=errors(403, 409))
def post_user(body: UserIn, acting: Annotated[Caller, Depends(admin)], session: SessionDep):
    try:
        user = create_user(session, body.username, body.password, body.role)
    except UsernameTaken as err:
        raise HTTPException(status.HTTP_409_CONFLICT, str(err)) from None
    user.must_change_password = body.must_change_password
    audit(session, acting, "create", "user", user.id)
    return user_out(user)


@router.patch("/users/{user_id}", response_model=UserOut, responses=errors(403, 404, 409))
async def patch_user(user_id: int, body: UserPatch, acting: Annotated[Caller, Depends(admin)], session: SessionDep):
    """Disables (or enables again) a user: a disabled user's every token is refused at once.
    Requires a new password of them (or no longer): their log-ins and viewer links end, and
    the next log-in is refused until they choose one (``/auth/password-change``)."""
    user = session.get(User, user_id) if in_range(user_id) else None
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no user {user_id}")
    if user.id == acting.id and body.disabled:
        raise HTTPException(status.HTTP_409_CONFLICT, "an admin may not disable their own account")
    if user.id == acting.id and body.must_change_password:
        raise HTTPException(status.HTTP_409_CONFLICT, "change your own password with POST /api/v1/users/me/password")
    if body.disabled is not None:
        user.disabled = body.disabled
    if body.must_change_password is not None:
        user.must_change_password = body.must_change_password
        if body.must_change_password:
            _end_log_ins(session, user.id)
    audit(session, acting, "update", "user", user.id)
    return user_out(user)
