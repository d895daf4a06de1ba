"""Accounts: password hashes (argon2) and user creation, the one way both the CLI and the
API make a user."""

from __future__ import annotations

import secrets
import threading
from functools import cache
from pathlib import Path

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from ..config import settings
from .models import User

_hasher = PasswordHasher()
MIN_PASSWORD_LENGTH = 12
COMMON_PASSWORDS = Path(__file__).with_name("common_passwords.txt")
HASH_WAIT_S = 10.0  # a hash that cannot start within this is refused (503), not queued without end


class UsernameTaken(ValueError):
    """Another account has this username."""


class WeakPassword(ValueError):
    """The password is too short or too common to be a password."""


class HashingBusy(RuntimeError):
    """Every hashing slot stayed taken for HASH_WAIT_S: the process is saturated."""


@cache
def _slots() -> threading.BoundedSemaphore:
    """Bounds the argon2 work in flight (64 MiB each) whatever the thread pool's size, so
    a flood of log-ins cannot exhaust the memory."""
    return threading.BoundedSemaphore(settings().hash_concurrency)


def _bounded(work, *args):
    if not _slots().acquire(timeout=HASH_WAIT_S):
        raise HashingBusy("too many password checks at once; try again shortly")
    try:
        return work(*args)
    finally:
        _slots().release()


@cache
def _common() -> frozenset[str]:
    lines = COMMON_PASSWORDS.read_text().splitlines()
    return frozenset(line.strip().lower() for line in lines if line.strip() and not line.startswith("#"))


def password_problem(password: str) -> str | None:
    """Why a password may not be used, or None: NIST SP 800-63B's rule (length, and not a
    known common password) rather than composition rules that push people to patterns."""
    if len(password) < MIN_PASSWORD_LENGTH:
        return f"at least {MIN_PASSWORD_LENGTH} characters"
    if password.lower() in _common():
        return "this is one of the most common passwords; choose another"
    return None


def check_password(password: str) -> None:
    """Raise WeakPassword unless ``password`` may be used."""
    if (problem := password_problem(password)) is not None:
        raise WeakPassword(problem)


def hash_password(password: str) -> str:
    return _bounded(_hasher.hash, password)


def _verify(password_hash: str, password: str) -> bool:
    try:
        return _hasher.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False


def verify_password(password_hash: str, password: str) -> bool:
    return _bounded(_verify, password_hash, password)


@cache
def _dummy_hash() -> str:
    return _hasher.hash(secrets.token_urlsafe(16))


def verify_login(user: User | None, password: str) -> bool:
    """Whether ``password`` is ``user``'s; an unknown user costs the same argon2 hash (of a
    dummy), so the answer's time does not tell which usernames exist."""
    return verify_password(_dummy_hash() if user is None else user.password_hash, password) and user is not None


def create_user(session: Session, username: str, password: str, role: str) -> User:
    """A new user in ``session`` (flushed, so it has its id); UsernameTaken if the name is,
    WeakPassword if the password may not be used."""
    check_password(password)
    if session.scalar(select(User).where(User.username == username)) is not None:
        raise UsernameTaken(f"username {username!r} is taken")
    user = User(username=username, password_hash=hash_password(password), role=role)
    session.add(user)
    session.flush()
    return user
