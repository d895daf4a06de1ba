"""Configuration: environment variables with defaults, read in one place.

ACLDSS_DATA_DIR       data folder (default ./var): SQLite database, queue, secret key
ACLDSS_DATABASE_URL   SQLAlchemy URL (default: SQLite file acldss.db in the data folder)
ACLDSS_QUEUE_URL      redis://... for RedisHuey; default: SQLite file queue.db in the data folder
ACLDSS_SECRET_KEY     salt for token hashes (default: generated once into the data folder)
ACLDSS_HOST, ACLDSS_PORT, ACLDSS_VIEWER_PORT
ACLDSS_LEASE_SECONDS  how long a worker owns a running job between renewals (default 60)
ACLDSS_TOKEN_HOURS    lifetime of a login token (default 12)
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path


@dataclass(frozen=True)
class Settings:
    data_dir: Path
    database_url: str
    queue_url: str
    secret_key: str
    host: str
    port: int
    viewer_port: int
    lease_seconds: float
    token_hours: float
    job_processes: int  # processes one job's engine work may use (huey's process workers may not fork)


def _secret(data_dir: Path) -> str:
    path = data_dir / "secret_key"
    if not path.exists():
        path.write_text(secrets.token_hex(32))
        path.chmod(0o600)
    return path.read_text().strip()


@lru_cache
def settings() -> Settings:
    env = os.environ
    data_dir = Path(env.get("ACLDSS_DATA_DIR", "var")).resolve()
    data_dir.mkdir(parents=True, exist_ok=True)
    return Settings(
        data_dir=data_dir,
        database_url=env.get("ACLDSS_DATABASE_URL") or f"sqlite:///{data_dir / 'acldss.db'}",
        queue_url=env.get("ACLDSS_QUEUE_URL") or f"sqlite:///{data_dir / 'queue.db'}",
        secret_key=env.get("ACLDSS_SECRET_KEY") or _secret(data_dir),
        host=env.get("ACLDSS_HOST", "127.0.0.1"),
        port=int(env.get("ACLDSS_PORT", "8000")),
        viewer_port=int(env.get("ACLDSS_VIEWER_PORT", "8080")),
        lease_seconds=float(env.get("ACLDSS_LEASE_SECONDS", "60")),
        token_hours=float(env.get("ACLDSS_TOKEN_HOURS", "12")),
        job_processes=int(env.get("ACLDSS_JOB_PROCESSES", "1")),
    )
