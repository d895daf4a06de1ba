"""The queue: SqliteHuey in the data folder by default, RedisHuey for a redis:// URL; its
messages JSON, never pickle (``serializer.py``)."""

from __future__ import annotations

from huey import RedisHuey, SqliteHuey

from ..config import settings
from .run import run_job
from .serializer import JsonSerializer


def _make_huey():
    url = settings().queue_url
    if url.startswith(("redis://", "rediss://")):
        return RedisHuey("acldss", url=url, serializer=JsonSerializer())
    return SqliteHuey("acldss", filename=url.removeprefix("sqlite:///"), serializer=JsonSerializer())


HUEY = _make_huey()


@HUEY.task(retries=0)
def execute(job_id: str) -> None:
    """Run a job; its row says whether it is still ours to run (see state.claim), and a
    transient failure comes back after the delay the job's row set."""
    delay = run_job(job_id)
    if delay is not None:
        enqueue(job_id, delay)


def enqueue(job_id: str, delay_s: float = 0.0) -> None:
    if delay_s > 0:
        execute.schedule((job_id,), delay=delay_s)
    else:
        execute(job_id)


def reachable() -> bool:
    try:
        HUEY.pending_count()
        return True
    except Exception:  # any storage error means: not reachable
        return False
