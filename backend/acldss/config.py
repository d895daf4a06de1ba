"""Configuration: environment variables with defaults, read in one place.

ACLDSS_DATA_DIR       data folder (default ./var): SQLite database, queue, secret key
ACLDSS_DATABASE_URL   SQLAlchemy URL (default: SQLite file acldss.db in the data folder)
ACLDSS_QUEUE_URL      redis://... for RedisHuey; default: SQLite file queue.db in the data folder
ACLDSS_SECRET_KEY     salt for token hashes (default: generated once into the data folder)
ACLDSS_HOST, ACLDSS_PORT, ACLDSS_VIEWER_PORT
                      the listeners: web app and API (default 8000), 3D viewer (default 8001)
ACLDSS_APP_ORIGIN, ACLDSS_VIEWER_ORIGIN
                      their public origins behind a reverse proxy (default: the request's host with
                      the listener's port); the viewer must have an origin of its own (api/origins.py)
ACLDSS_LEASE_SECONDS  how long a worker owns a running job between renewals (default 60)
ACLDSS_WORKERS        job workers the deployment runs in all, on every machine (default: `acldss serve
                      --workers`' count, else 2); the two defaults below follow it
ACLDSS_DISPATCH_AHEAD jobs on the queue at once; the others wait in the outbox, dispatched least-loaded
                      user first (default: the workers + 1, so a freed worker finds a job waiting)
ACLDSS_USER_MAX_RUNNING, ACLDSS_USER_MAX_JOBS
                      per user: jobs on the queue or running at once (default: the workers, which must
                      stay below DISPATCH_AHEAD: there is always room on the queue for another user's
                      job), and jobs queued or running in all (default 2000, two full report batches);
                      beyond, 429
ACLDSS_TIME_LIMIT_<KIND>_S
                      a job of that kind (CALIBRATION, PLAN, LACHMAN, REPORT, OPTIMISE) running longer is
                      stopped and failed (defaults: TIME_LIMITS_S)
ACLDSS_JOB_PROCESSES  engine processes per job (default 1; see jobs/run.py)
ACLDSS_WORKER_NICE    how much lower the workers' CPU priority is than the API's (default 10)
ACLDSS_TOKEN_HOURS    lifetime of a login token (default 12)
ACLDSS_API_KEY_DAYS   lifetime of an API key (default 90)
ACLDSS_LOGIN_WINDOW_S, ACLDSS_LOGIN_USER_FAILURES, ACLDSS_LOGIN_MAX_DELAY_S, ACLDSS_LOGIN_ADDRESS_FAILURES
                      log-in throttling over a sliding window (default 900 s; api/throttle.py): per
                      username, after USER_FAILURES failures (default 10) delays doubling from 2 s up to
                      MAX_DELAY_S (default 300); per client address, at most ADDRESS_FAILURES failures
                      (default 100; its old name ACLDSS_LOGIN_ADDRESS_ATTEMPTS is still read); 429 beyond
ACLDSS_TRUSTED_PROXIES
                      the reverse proxies whose X-Forwarded-For is believed (comma-separated addresses
                      or networks; default none: every client is the address it connects from)
ACLDSS_SESSION_IDLE_MINUTES
                      a log-in's token unused this long is refused (default 30; API keys are exempt)
ACLDSS_HASH_CONCURRENCY password hashes computed at once per process (default 2; argon2 takes 64 MiB each)
ACLDSS_MAX_BODY_BYTES largest request body the API reads (default 4 MiB); larger ones get 413
ACLDSS_GAIT_TRIAL     folder of the walking trial plans judge gait by (OpenSim files: *_ik.mot, *_grf.mot,
                      the ExternalLoads .xml and the .osim; default: the shared test data beside a source
                      checkout, ../shared/testdata/gait, and none for an installed wheel; "off": none);
                      without one, plans' gait column is the schematic sweep
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from .resources import checkout_shared

# generous bounds, not estimates: a default calibration takes 1-10 s, a default plan 10-60 s, a
# plan over 64 knees drawn from the posterior a few minutes, a report a plan's time and a page
TIME_LIMITS_S = {"calibration": 900.0, "plan": 1800.0, "lachman": 300.0, "report": 1800.0, "optimise": 600.0}


@dataclass(frozen=True)
class Settings:
    data_dir: Path
    database_url: str
    queue_url: str
    secret_key: str
    host: str
    port: int
    viewer_port: int
    app_origin: str | None
    viewer_origin: str | None
    lease_seconds: float
    dispatch_ahead: int  # jobs waiting on the queue at once (the rest wait in the outbox, in fair order)
    user_max_running: int  # one user's jobs on the queue or running at once
    user_max_jobs: int  # one user's jobs queued or running; beyond, 429
    time_limits_s: dict  # per job kind: a job running longer is stopped and failed
    worker_nice: int  # the workers' CPU priority below the API's (os.nice increment)
    token_hours: float
    api_key_days: float
    login_window_s: float
    login_user_failures: int  # failures of a username before its attempts are delayed
    login_max_delay_s: float  # the longest of those delays
    login_address_failures: int  # failures of a client address before it waits for the window
    trusted_proxies: str  # comma-separated; empty: none (uvicorn's proxy headers off)
    session_idle_minutes: float
    hash_concurrency: int
    max_body_bytes: int  # a 1,000-patient batch of typical tests is about 1.5 MB
    job_processes: int  # processes one job's engine work may use (huey's process workers may not fork)


def _secret(data_dir: Path) -> str:
    """The data folder's secret key, made on first use with mode 0600 from its creation (a
    chmod after writing would leave a moment when others may read it)."""
    path = data_dir / "secret_key"
    try:
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        path.chmod(0o600)  # one made by an older version with the umask's mode
        return path.read_text().strip()
    with os.fdopen(descriptor, "w") as handle:
        handle.write(secrets.token_hex(32))
    return path.read_text().strip()


@lru_cache
def settings() -> Settings:
    env = os.environ
    data_dir = Path(env.get("ACLDSS_DATA_DIR", "var")).resolve()
    data_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
    data_dir.chmod(0o700)  # the patients' database and the secret key: this user's alone
    workers = int(env.get("ACLDSS_WORKERS", "2"))
    dispatch_ahead = int(env.get("ACLDSS_DISPATCH_AHEAD", str(workers + 1)))
    user_max_running = int(env.get("ACLDSS_USER_MAX_RUNNING", str(workers)))
    if not 1 <= user_max_running < dispatch_ahead:
        raise ValueError(f"ACLDSS_USER_MAX_RUNNING ({user_max_running}) must be at least 1 and below "
                         f"ACLDSS_DISPATCH_AHEAD ({dispatch_ahead}): else one user's jobs can fill the queue and "
                         "another's wait behind all of them")
    return Settings(
        data_dir=data_dir,
        database_url=env.get("ACLDSS_DATABASE_URL") or f"sqlite:///{data_dir / 'acldss.db'}",
        queue_url=env.get("ACLDSS_QUEUE_URL") or f"sqlite:///{data_dir / 'queue.db'}",
        secret_key=env.get("ACLDSS_SECRET_KEY") or _secret(data_dir),
        host=env.get("ACLDSS_HOST", "127.0.0.1"),
        port=int(env.get("ACLDSS_PORT", "8000")),
        viewer_port=int(env.get("ACLDSS_VIEWER_PORT", "8001")),
        app_origin=env.get("ACLDSS_APP_ORIGIN", "").rstrip("/") or None,
        viewer_origin=env.get("ACLDSS_VIEWER_ORIGIN", "").rstrip("/") or None,
        lease_seconds=float(env.get("ACLDSS_LEASE_SECONDS", "60")),
        dispatch_ahead=dispatch_ahead,
        user_max_running=user_max_running,
        user_max_jobs=int(env.get("ACLDSS_USER_MAX_JOBS", "2000")),
        time_limits_s={kind: float(env.get(f"ACLDSS_TIME_LIMIT_{kind.upper()}_S", str(default)))
                       for kind, default in TIME_LIMITS_S.items()},
        worker_nice=int(env.get("ACLDSS_WORKER_NICE", "10")),
        token_hours=float(env.get("ACLDSS_TOKEN_HOURS", "12")),
        api_key_days=float(env.get("ACLDSS_API_KEY_DAYS", "90")),
        login_window_s=float(env.get("ACLDSS_LOGIN_WINDOW_S", "900")),
        login_user_failures=int(env.get("ACLDSS_LOGIN_USER_FAILURES", "10")),
        login_max_delay_s=float(env.get("ACLDSS_LOGIN_MAX_DELAY_S", "300")),
        login_address_failures=int(env.get("ACLDSS_LOGIN_ADDRESS_FAILURES")
                                   or env.get("ACLDSS_LOGIN_ADDRESS_ATTEMPTS", "100")),
        trusted_proxies=env.get("ACLDSS_TRUSTED_PROXIES", "").strip(),
        session_idle_minutes=float(env.get("ACLDSS_SESSION_IDLE_MINUTES", "30")),
        hash_concurrency=int(env.get("ACLDSS_HASH_CONCURRENCY", "2")),
        max_body_bytes=int(env.get("ACLDSS_MAX_BODY_BYTES", str(4 * 2**20))),
        job_processes=int(env.get("ACLDSS_JOB_PROCESSES", "1")),
    )


CHECKOUT_TRIAL = checkout_shared("gait")  # None for an installed wheel: ACLDSS_GAIT_TRIAL names its trial


def gait_trial() -> Path | None:
    """The walking trial's folder (read alone: the CLI's simulations need no data folder)."""
    if value := os.environ.get("ACLDSS_GAIT_TRIAL"):
        return None if value == "off" else Path(value).resolve()
    return CHECKOUT_TRIAL if CHECKOUT_TRIAL is not None and CHECKOUT_TRIAL.is_dir() else None
