"""The queue: SqliteHuey in the data folder by default, RedisHuey for a redis:// URL; its
messages JSON, never pickle (``serializer.py``)."""

from __future__ import annotations

import logging
import threading
import time

from huey import RedisHuey, SqliteHuey

from ..config import settings
from . import dispatch
from .run import run_job
from .serializer import JsonSerializer


def _make_huey():
    url = settings().queue_url
    if url.startswith(("redis://", "rediss://")):
        return RedisHuey("acldss", url=url, serializer=JsonSerializer())
    return SqliteHuey("acldss", filename=url.removeprefix("sqlite:///"), serializer=JsonSerializer())


HUEY = _make_huey()
log = logging.getLogger("acldss.jobs")


@HUEY.task(retries=0)
def execute(job_id: str) -> None:
    """Run a job (its row says whether it is still ours to run: see state.claim), then fill
    the place it leaves on the queue."""
    run_job(job_id)
    dispatch_now()


def dispatch_now() -> int:
    """One round of the outbox (``dispatch.py``): jobs the queue lost marked again, then the
    chosen jobs sent.  Called after a job is created or finished, and by the reaper."""
    dispatch.recover_lost(queue_empty=HUEY.pending_count() == 0)
    return dispatch.dispatch(execute)  # calling the task enqueues it


_woken = threading.Event()
_dispatcher: threading.Thread | None = None
_starting = threading.Lock()


def dispatch_soon() -> None:
    """Wakes this process's dispatching thread after jobs were created, so that they start at
    once without the request waiting on the queue: one round serves every job created
    meanwhile (rounds at most every ``ROUND_EVERY_S``: a burst of 1,000 jobs is not 1,000
    rounds).  If the queue is unreachable they stay in the outbox for the reaper's rounds."""
    global _dispatcher
    with _starting:
        if _dispatcher is None or not _dispatcher.is_alive():
            _dispatcher = threading.Thread(target=_dispatch_when_woken, name="acldss-dispatch", daemon=True)
            _dispatcher.start()
    _woken.set()


ROUND_EVERY_S = 0.02  # a burst of creations shares rounds; a job still starts within this


def _dispatch_when_woken() -> None:
    while True:
        _woken.wait()
        _woken.clear()
        try:
            dispatch_now()
        except Exception as err:  # noqa: BLE001 - the queue's or the database's: the outbox keeps the jobs
            log.warning("dispatch after create: %s; the reaper will send the job(s)", type(err).__name__)
        time.sleep(ROUND_EVERY_S)


def reachable() -> bool:
    try:
        HUEY.pending_count()
        return True
    except Exception:  # any storage error means: not reachable
        return False
