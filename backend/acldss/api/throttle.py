"""Log-in rate limits: failed attempts per username and all attempts per client address
within a sliding window, counted in the database (``login_attempts``) so that every API
process shares them.  About forty lines against the database the service already has,
where a limiter library would bring its own storage (Redis) to configure and run."""

from __future__ import annotations

import math
from datetime import timedelta

from sqlalchemy import delete, func, select

from ..config import settings
from ..db.models import LoginAttempt, as_utc, now
from ..db.session import new_session


def _wait(session, condition, limit: int) -> int | None:
    """Seconds until the oldest attempt matching ``condition`` leaves the window, if the
    window already holds ``limit`` of them."""
    window = settings().login_window_s
    count, oldest = session.execute(select(func.count(), func.min(LoginAttempt.at)).where(
        condition, LoginAttempt.at >= now() - timedelta(seconds=window))).one()
    if count < limit:
        return None
    return max(1, math.ceil(window - (now() - as_utc(oldest)).total_seconds()))


class TooManyAttempts(Exception):
    """A limit is reached: try again after ``wait_s`` seconds."""

    def __init__(self, wait_s: int):
        super().__init__(f"too many log-in attempts; try again in {wait_s} s")
        self.wait_s = wait_s


def begin_attempt(username: str, address: str) -> int:
    """A log-in attempt counted (as failed until it succeeds) and its id, committed before
    the password is hashed so that parallel guesses count too; TooManyAttempts when a limit
    refuses it, before any hashing."""
    username = username[:64]
    with new_session() as session, session.begin():
        session.execute(delete(LoginAttempt).where(
            LoginAttempt.at < now() - timedelta(seconds=settings().login_window_s)))
        if (wait_s := retry_after(session, username, address)) is not None:
            raise TooManyAttempts(wait_s)
        attempt = LoginAttempt(username=username, address=address)
        session.add(attempt)
        session.flush()
        return attempt.id


def retry_after(session, username: str, address: str) -> int | None:
    """Seconds before this username or address may try again; None if it may now."""
    waits = [_wait(session, (LoginAttempt.username == username[:64]) & LoginAttempt.failed,
                   settings().login_user_failures),
             _wait(session, LoginAttempt.address == address, settings().login_address_attempts)]
    return max((w for w in waits if w is not None), default=None)


def succeeded(attempt_id: int, username: str) -> None:
    """The password was right: the username's failures are forgiven (its address still counts)."""
    with new_session() as session, session.begin():
        session.execute(delete(LoginAttempt).where(LoginAttempt.username == username[:64], LoginAttempt.failed,
                                                   LoginAttempt.id != attempt_id))
        session.get(LoginAttempt, attempt_id).failed = False
