"""Bearer tokens (random, stored only as a keyed hash); passwords are db.accounts'."""

from __future__ import annotations

import hashlib
import hmac
import secrets

from ..config import settings


def token_hash(token: str) -> str:
    return hmac.new(settings().secret_key.encode(), token.encode(), hashlib.sha256).hexdigest()


def new_token(prefix: str) -> tuple[str, str]:
    """A token to hand out once, and the hash to store."""
    token = f"{prefix}_{secrets.token_urlsafe(32)}"
    return token, token_hash(token)
