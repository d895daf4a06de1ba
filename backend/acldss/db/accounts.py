"""Accounts: password hashes (argon2) and user creation, the one way both the CLI and the
API make a user."""

from __future__ import annotations

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from .models import User

_hasher = PasswordHasher()


class UsernameTaken(ValueError):
    """Another account has this username."""


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    try:
        return _hasher.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False


def create_user(session: Session, username: str, password: str, role: str) -> User:
    """A new user in ``session`` (flushed, so it has its id); UsernameTaken if the name is."""
    if session.scalar(select(User).where(User.username == username)) is not None:
        raise UsernameTaken(f"username {username!r} is taken")
    user = User(username=username, password_hash=hash_password(password), role=role)
    session.add(user)
    session.flush()
    return user
