"""Worker processes for the sweeps (calibration starts, planning candidates)."""

from __future__ import annotations

import multiprocessing
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait


class Cancelled(RuntimeError):
    """A sweep stopped at the caller's request; nothing it computed is returned."""


def process_context():
    """Forked where this process runs a single thread (the CLI, a job worker), so that the
    workers start with the compiled kernels in memory (about 2 s less than a fresh
    interpreter); from a fork server otherwise, since forking a threaded process can
    deadlock."""
    single = threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if single else "forkserver")


def run_all(fn, tasks: list, workers: int | None = None, progress=None, cancel=None, what: str = "tasks") -> list:
    """``fn(task)`` for every task over worker processes, results in task order.
    ``progress(fraction, message)`` after each finished task; ``cancel()``, asked as
    often and at least five times a second, stops the sweep (Cancelled) when true."""
    if not tasks:
        return []
    workers = max(1, min(workers or multiprocessing.cpu_count(), len(tasks)))
    if workers == 1:  # in this process: for job workers, whose processes may not have children
        results = []
        for k, task in enumerate(tasks):
            if cancel is not None and cancel():
                raise Cancelled(f"cancelled with {len(tasks) - k} of {len(tasks)} {what} unfinished")
            results.append(fn(task))
            if progress is not None:
                progress((k + 1) / len(tasks), f"{k + 1} of {len(tasks)} {what} done")
        return results
    with ProcessPoolExecutor(workers, mp_context=process_context()) as pool:
        futures = [pool.submit(fn, task) for task in tasks]
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            if cancel is not None and cancel():
                pool.shutdown(wait=False, cancel_futures=True)
                raise Cancelled(f"cancelled with {len(pending)} of {len(tasks)} {what} unfinished")
            if progress is not None:
                done = len(tasks) - len(pending)
                progress(done / len(tasks), f"{done} of {len(tasks)} {what} done")
        return [f.result() for f in futures]
