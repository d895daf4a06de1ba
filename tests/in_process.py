"""The API in the test's own process: ``create_app()`` behind FastAPI's TestClient, on a
fresh SQLite database in a temporary folder (or the PostgreSQL test database, emptied),
the queue in memory and one job worker in a thread of this process (``QueueWorker``).
For the tests of what the API answers; the process boundary (workers killed, deployment,
the browser, the fuzzer, the viewer's own listener, websockets) keeps real servers
(``service.Service``)."""

from __future__ import annotations

import io
import logging
import os
import signal
import subprocess
import threading
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from acldss.config import settings
from acldss.db import session as db_session
from acldss.db.accounts import create_user
from acldss.db.migrate import upgrade
from acldss.db.models import Job, JobStatus, now
from fastapi.testclient import TestClient
from huey.storage import MemoryStorage
from service import POSTGRES_URL, reset_postgres
from sqlalchemy import create_engine, select, update

CACHES = (settings, db_session.engine, db_session.session_factory)
ADDRESS = "127.0.0.1"  # the client's address, as a real server sees a local client's
UNFINISHED = (JobStatus.QUEUED, JobStatus.RUNNING)


class InProcess:
    """The same ``user``/``login``/``database``/``cli`` as ``service.Service``, answered in
    process.  ``url`` and ``viewer_url`` name the two listeners' ports (the request's server
    port is what tells them apart, as on a real server), though nothing listens on them."""

    def __init__(self, app, backend: str = "sqlite"):
        self.app, self.backend = app, backend
        config = settings()
        self.url = f"http://127.0.0.1:{config.port}"
        self.viewer_url = f"http://127.0.0.1:{config.viewer_port}"

    def client(self, headers: dict | None = None, address: str = ADDRESS, url: str | None = None) -> TestClient:
        """A client without a log-in (``headers`` to give one), from ``address``."""
        return TestClient(self.app, base_url=url or self.url, headers=headers or {}, client=(address, 50000))

    def user(self, username: str, role: str, password: str = "a-long-password") -> TestClient:
        with db_session.new_session() as session, session.begin():
            create_user(session, username, password, role)
        return self.login(username, password)

    def login(self, username: str, password: str = "a-long-password", address: str = ADDRESS) -> TestClient:
        token = self.client(address=address).post("/api/v1/auth/token",
                                                   data={"username": username, "password": password})
        assert token.status_code == 200, token.text
        return self.client({"Authorization": f"Bearer {token.json()['access_token']}"}, address)

    def database(self):
        """A new engine on the API's database (the caller disposes of it)."""
        return create_engine(settings().database_url)

    def cli(self, *args, stdin: str = "") -> subprocess.CompletedProcess:
        """The CLI's ``main`` on this API's database, in this process (its umask and SIGPIPE
        put back afterwards), answered as ``subprocess.run`` would."""
        from acldss.cli import main

        out, err = io.StringIO(), io.StringIO()
        umask, sigpipe = os.umask(0o077), signal.getsignal(signal.SIGPIPE)
        try:
            with pytest.MonkeyPatch.context() as patch, redirect_stdout(out), redirect_stderr(err):
                patch.setattr("sys.stdin", io.StringIO(stdin))
                try:
                    code = main(list(args))
                except SystemExit as exit:  # argparse's refusals
                    code = exit.code
        finally:
            os.umask(umask)
            signal.signal(signal.SIGPIPE, sigpipe)
        return subprocess.CompletedProcess(["acldss", *args], code, out.getvalue(), err.getvalue())


class QueueWorker:
    """One job worker in a thread: the queue's messages held in memory (huey's
    MemoryStorage) and each run as a worker runs it, apart from the dispatching thread.
    (Huey's immediate mode would run a job inside the dispatcher's transaction, whose row
    locks a PostgreSQL job's own claim then waits on for ever.)"""

    POLL_S = 0.05  # the queue's own poll: how soon a sent job starts

    def __init__(self, huey, run: bool = True):
        self.huey, self.storage = huey, huey.storage
        huey.storage = MemoryStorage(huey.name)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._work, name="acldss-test-worker", daemon=True)
        if run:  # else the queue only holds what is sent
            self.thread.start()

    def _work(self) -> None:
        while not self.stopping.is_set():
            task = self.huey.dequeue()
            if task is None:
                self.stopping.wait(self.POLL_S)
                continue
            try:
                self.huey.execute(task)
            except Exception:  # a task's error is its job's (run_job records it); the worker goes on
                logging.getLogger("acldss.jobs").exception("in-process worker: task %s", task.id)

    def stop(self) -> None:
        self.stopping.set()
        if self.thread.is_alive():
            self.thread.join(timeout=60)
        self.huey.storage = self.storage


def _stop_jobs(timeout_s: float = 120) -> None:
    """Cancels what is still queued or running and waits until nothing runs: a job left in
    the dispatching thread would go on into the next module's database."""
    engine = db_session.engine()
    with engine.begin() as connection:
        connection.execute(update(Job).where(Job.status == JobStatus.QUEUED)
                           .values(status=JobStatus.CANCELLED, message="cancelled", finished_at=now()))
        connection.execute(update(Job).where(Job.status == JobStatus.RUNNING).values(cancel_requested=True))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with engine.connect() as connection:
            if connection.scalar(select(Job.id).where(Job.status.in_(UNFINISHED)).limit(1)) is None:
                return
        time.sleep(0.2)
    raise AssertionError(f"jobs still running {timeout_s} s after they were cancelled")


def in_process(folder: Path, backend: str = "sqlite", worker: bool = True, **environment):
    """A generator for a fixture: the in-process API on a new database in ``folder`` (or the
    PostgreSQL test database, emptied), with ``environment`` set while it lives; put back
    afterwards.  ``worker=False``: no job worker (sent jobs stay queued)."""
    from acldss.api.app import create_app
    from acldss.jobs.queue import HUEY

    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ACLDSS_DATA_DIR", str(folder))
        for name in ("ACLDSS_DATABASE_URL", "ACLDSS_QUEUE_URL"):
            patch.delenv(name, raising=False)
        if backend == "postgresql":
            reset_postgres()
            patch.setenv("ACLDSS_DATABASE_URL", POSTGRES_URL)
        for name, value in environment.items():
            patch.setenv(name, value)
        for cache in CACHES:
            cache.cache_clear()
        upgrade()
        jobs = QueueWorker(HUEY, run=worker)
        try:
            yield InProcess(create_app(), backend)
        finally:
            try:
                _stop_jobs()
            finally:
                jobs.stop()
                db_session.engine().dispose()
                for cache in CACHES:
                    cache.cache_clear()
