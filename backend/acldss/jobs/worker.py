"""The worker: huey's consumer with process workers, and a reaper for lost jobs that also
dispatches the outbox."""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time

from ..config import settings
from ..db.session import engine
from . import state
from .queue import HUEY, dispatch_now

log = logging.getLogger("acldss.jobs")


DISPATCH_EVERY_S = 1.0  # the outbox's longest wait when no job is created or finished meanwhile


def reap_once() -> int:
    count = state.reap()
    if count:
        log.warning("re-queued %d job(s) whose worker stopped answering", count)
    return count


def reaper_loop(interval_s: float | None = None) -> None:
    """Lost jobs reaped every third of a lease, the outbox dispatched every second."""
    interval = interval_s or max(settings().lease_seconds / 3.0, 0.5)
    last_reap = 0.0
    while True:
        try:
            if time.monotonic() - last_reap >= interval:
                reap_once()
                last_reap = time.monotonic()
            dispatch_now()
        except Exception as err:  # the database or the queue may be restarting; try again next round
            log.warning("reaper: %s", type(err).__name__)
        time.sleep(min(DISPATCH_EVERY_S, interval))


def start_reaper_thread() -> threading.Thread:
    thread = threading.Thread(target=reaper_loop, name="acldss-reaper", daemon=True)
    thread.start()
    return thread


def run_workers(workers: int) -> None:
    """Blocks: ``workers`` job processes, plus a reaper process, all at a lower CPU priority
    (``ACLDSS_WORKER_NICE``) so that on a machine shared with the API a request is answered
    before the next slice of a simulation: jobs take seconds, a page should not."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    os.nice(settings().worker_nice)
    reaper = multiprocessing.get_context("spawn").Process(target=reaper_loop, name="acldss-reaper", daemon=True)
    reaper.start()
    engine().dispose()  # the job processes fork from here: each opens its own connections
    consumer = HUEY.create_consumer(workers=workers, worker_type="process", periodic=False, initial_delay=0.05,
                                    backoff=1.5, max_delay=1.0)
    try:
        consumer.run()
    finally:
        reaper.terminate()
