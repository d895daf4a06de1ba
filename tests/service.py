"""Starting the real service for tests: a server (and workers) in their own processes,
on a SQLite file or the PostgreSQL server on this machine, with the SQLite or Redis queue."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path

import httpx
from sqlalchemy import create_engine, text

# Under pytest-xdist each worker has a PostgreSQL database and a Redis database of its own,
# so two workers' services never share rows or queue messages; the database is this run's
# too (another run beside it, on this shared machine, would empty it under the tests)
WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")  # gw0, gw1, ...; empty without xdist
RUN = os.environ.get("PYTEST_XDIST_TESTRUNUID", "")[:12] or str(os.getpid())
POSTGRES_SERVER = "postgresql+psycopg://postgres@127.0.0.1:5432"
POSTGRES_URL = f"{POSTGRES_SERVER}/test_{RUN}_{WORKER or 'main'}"
REDIS_URL = f"redis://127.0.0.1:6379/{15 - int(WORKER.removeprefix('gw') or 0)}"
PG_BIN = next(iter(sorted(Path("/usr/lib/postgresql").glob("*/bin"))), None)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _on_the_server(statement: str = "") -> bool:
    """``statement`` about this run's database (``{name}``), run from the server's ``test``
    database; then whether this run's database exists."""
    name = POSTGRES_URL.rsplit("/", 1)[1]
    admin = create_engine(f"{POSTGRES_SERVER}/test", isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as connection:
            if statement:
                connection.execute(text(statement.format(name=name)))
            return bool(connection.scalar(text("SELECT 1 FROM pg_database WHERE datname = :n"), {"n": name}))
    finally:
        admin.dispose()


def reset_postgres() -> None:
    if not _on_the_server():  # this run's and worker's database, made on first use
        _on_the_server('CREATE DATABASE "{name}"')
    engine = create_engine(POSTGRES_URL)
    with engine.begin() as connection:
        connection.execute(text("DROP SCHEMA public CASCADE"))
        connection.execute(text("CREATE SCHEMA public"))
    engine.dispose()


def drop_postgres() -> None:
    """This run's database dropped, if it made one (at the end of the run)."""
    with suppress(Exception):  # no server, or none made: nothing to drop
        _on_the_server('DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def empty_database(backend: str, tmp_path: Path) -> str:
    """The URL of an empty database for a migration test: a new SQLite file, or the
    PostgreSQL test database emptied."""
    if backend == "sqlite":
        return f"sqlite:///{tmp_path / 'm.db'}"
    reset_postgres()
    return POSTGRES_URL


@contextmanager
def private_postgres():
    """A PostgreSQL server of the test's own (a new cluster on a free port), for a test that
    stops and starts the database: the machine's server stays up for every other test.
    Yields (its URL, pg_ctl as the postgres user on it)."""
    folder = Path(tempfile.mkdtemp(prefix="acldss-pg-"))
    shutil.chown(folder, "postgres")
    data, port = folder / "data", free_port()

    def as_postgres(*command):
        return subprocess.run(["runuser", "-u", "postgres", "--", *command], check=True, capture_output=True)

    def control(action: str):
        options = f"-p {port} -k {folder} -c listen_addresses=127.0.0.1 -c fsync=off"
        extra = ["-m", "fast"] if action == "stop" else ["-o", options]
        return as_postgres(str(PG_BIN / "pg_ctl"), "-D", str(data), "-w", "-l", str(folder / "log"), *extra, action)

    as_postgres(str(PG_BIN / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8")
    control("start")
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/postgres", control
    finally:
        with suppress(subprocess.CalledProcessError):
            control("stop")
        shutil.rmtree(folder, ignore_errors=True)


def reset_redis() -> None:
    import redis

    redis.Redis.from_url(REDIS_URL).flushdb()


def environment(data_dir: Path, backend: str, **extra) -> dict:
    env = {**os.environ, "ACLDSS_DATA_DIR": str(data_dir), **extra}
    env.pop("ACLDSS_DATABASE_URL", None)
    env.pop("ACLDSS_QUEUE_URL", None)
    if backend == "postgresql":
        env["ACLDSS_DATABASE_URL"] = POSTGRES_URL
        env["ACLDSS_QUEUE_URL"] = REDIS_URL
    return env


READY_WITHIN_S = 120  # a loaded 2-core machine imports the engine slowly


# records the HTTP tests send: a patient, the injured and the healthy knee's Lachman tests, a small plan
PATIENT = {"code": "KNEE-017", "birth_year": 1994, "sex": "female", "height_m": 1.68, "mass_kg": 61.0,
           "injured_side": "left"}
INJURED = {"device": "KT-1000", "flexion_deg": 25, "knee": "injured", "date": "2026-11-02",
           "points": [{"force_n": 0, "anterior_translation_mm": 0.0}, {"force_n": 30, "anterior_translation_mm": 3.4},
                      {"force_n": 67, "anterior_translation_mm": 7.4}, {"force_n": 89, "anterior_translation_mm": 9.0},
                      {"force_n": 134, "anterior_translation_mm": 11.8}]}
HEALTHY = {**INJURED, "knee": "contralateral",
           "points": [{"force_n": 0, "anterior_translation_mm": 0.0}, {"force_n": 67, "anterior_translation_mm": 3.4},
                      {"force_n": 89, "anterior_translation_mm": 3.9}, {"force_n": 134, "anterior_translation_mm": 4.7}]}
SMALL_PLAN = {"options": {"bundles": ["single", "double"], "tibial_offsets_mm": [[0, 0], [-5, 0]],
                          "tensions": [{"pretension_n": 20}]}}


@dataclass
class Service:
    env: dict
    port: int
    viewer_port: int = field(default_factory=free_port)
    processes: list = field(default_factory=list)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def viewer_url(self) -> str:
        """The viewer's own listener (its own origin)."""
        return f"http://127.0.0.1:{self.viewer_port}"

    def cli(self, *args, stdin: str = "") -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "acldss.cli", *args], input=stdin, env=self.env,
                              capture_output=True, text=True, timeout=120)

    def start(self, *args) -> subprocess.Popen:
        process = subprocess.Popen([sys.executable, "-m", "acldss.cli", *args], env=self.env,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        self.processes.append(process)
        return process

    def serve(self, workers: int = 1, ready: str = "/readyz", api_workers: int = 2, options=()) -> subprocess.Popen:
        """The server (``options``: more of serve's own), once ``ready`` answers 200
        (``/healthz`` for one whose queue is down); an error as soon as it exits."""
        process = self.start("serve", "--port", str(self.port), "--viewer-port", str(self.viewer_port),
                             "--workers", str(workers), "--api-workers", str(api_workers), *options)
        deadline = time.monotonic() + READY_WITHIN_S
        while time.monotonic() < deadline and process.poll() is None:
            try:
                if httpx.get(f"{self.url}{ready}", timeout=2).status_code == 200:
                    return process
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        self.stop()  # a fixture that fails to start never reaches its own teardown
        raise RuntimeError(f"the server did not become ready within {READY_WITHIN_S} s (exit {process.poll()})")

    def kill(self, process, sig=signal.SIGKILL) -> None:
        """Signal the process's whole group (its job processes too); SIGKILL if it lingers."""
        try:
            os.killpg(process.pid, sig)
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=15)
        except ProcessLookupError:
            pass
        try:
            os.killpg(process.pid, signal.SIGKILL)  # stragglers of the group
        except ProcessLookupError:
            pass

    def stop(self) -> None:
        for process in self.processes:
            self.kill(process, signal.SIGTERM)

    def user(self, username: str, role: str, password: str = "a-long-password") -> httpx.Client:
        made = self.cli("user", "create", "--username", username, "--role", role, stdin=password + "\n")
        assert made.returncode == 0, made.stderr
        return self.login(username, password)

    def database(self):
        """An engine on the service's database (its SQLite file unless a URL is set)."""
        return create_engine(self.env.get("ACLDSS_DATABASE_URL") or f"sqlite:///{self.env['ACLDSS_DATA_DIR']}/acldss.db")

    def login(self, username: str, password: str = "a-long-password") -> httpx.Client:
        token = httpx.post(f"{self.url}/api/v1/auth/token", data={"username": username, "password": password})
        assert token.status_code == 200, token.text
        return httpx.Client(base_url=self.url, timeout=60,
                            headers={"Authorization": f"Bearer {token.json()['access_token']}"})


def clinician_made_by(admin: httpx.Client, service: Service, username: str) -> httpx.Client:
    """A clinician account made through the API by ``admin``, logged in."""
    made = admin.post("/api/v1/users", json={"username": username, "password": "a-long-password", "role": "clinician"})
    assert made.status_code == 201, made.text
    return service.login(username)


def patient_of(client: httpx.Client, patient: dict) -> dict:
    """A patient record made through the API."""
    made = client.post("/api/v1/patients", json=patient)
    assert made.status_code == 201, made.text
    return made.json()


def wait_for(client: httpx.Client, job_url: str, timeout_s: float = 240, until=("succeeded", "failed", "cancelled")):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(job_url).json()
        if job["status"] in until:
            return job
        time.sleep(0.3)
    raise AssertionError(f"job did not finish: {job}")


def planned_patient(service: Service, username: str, patient: dict, test: dict, plan: dict) -> tuple:
    """A clinician's patient with one Lachman test, calibrated (2 starts) and planned through
    the API: (the clinician's client, the patient's id, the finished plan job)."""
    doctor = service.user(username, "clinician")
    pid = patient_of(doctor, patient)["id"]
    assert doctor.post(f"/api/v1/patients/{pid}/lachman-tests", json=test).status_code == 201
    job = wait_for(doctor, doctor.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 2}).json()["status_url"])
    assert job["status"] == "succeeded", job
    job = wait_for(doctor, doctor.post(f"/api/v1/patients/{pid}/plans", json=plan).json()["status_url"])
    assert job["status"] == "succeeded", job
    return doctor, pid, job
