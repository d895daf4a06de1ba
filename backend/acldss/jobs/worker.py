"""The worker: huey's consumer with process workers, and a reaper for lost jobs."""

from __future__ import annotations

import logging
import multiprocessing
import threading
import time

from ..config import settings
from ..db.session import engine
from . import state
from .queue import HUEY, enqueue

log = logging.getLogger("acldss.jobs")


def reap_once() -> int:
    ids = state.reap()
    for job_id in ids:
        enqueue(job_id)
    if ids:
        log.warning("re-queued %d job(s) whose worker stopped answering", len(ids))
    return len(ids)


def reaper_loop(interval_s: float | None = None) -> None:
    interval = interval_s or max(settings().lease_seconds / 3.0, 0.5)
    while True:
        try:
            reap_once()
        except Exception as err:  # the database may be restarting; try again next round
            log.warning("reaper: %s", type(err).__name__)
        time.sleep(interval)


def start_reaper_thread() -> threading.Thread:
    thread = threading.Thread(target=reaper_loop, name="acldss-reaper", daemon=True)
    thread.start()
    return thread


def run_workers(workers: int) -> None:
    """Blocks: ``workers`` job processes, plus a reaper process."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    reaper = multiprocessing.get_context("spawn").Process(target=reaper_loop, name="acldss-reaper", daemon=True)
    reaper.start()
    engine().dispose()  # the job processes fork from here: each opens its own connections
    consumer = HUEY.create_consumer(workers=workers, worker_type="process", periodic=False, initial_delay=0.05,
                                    backoff=1.5, max_delay=1.0)
    try:
        consumer.run()
    finally:
        reaper.terminate()
