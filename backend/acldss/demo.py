"""``acldss demo``: the service on a data folder of its own, with a demo clinician and two
example patients calibrated and planned, so that a newcomer sees the whole flow in the web
app (a ranking, its curves, the 3D viewer) minutes after installing.

The patients go in over the HTTP API and their jobs through the web app's own routes, so
they are validated, audited and computed by the local workers as any clinician's are.  The
real data folder is never touched: the demo's folder carries a marker file, a folder
without it is neither used nor reset, and the database, queue and secret key are the demo
folder's own whatever the environment names.  The clinician's password is generated,
printed once and never stored; a later run reaches the API with a log-in token it makes in
the demo's database, as a log-in would, and revokes it when done.
"""

from __future__ import annotations

import os
import secrets
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path

import httpx

from .resources import EXAMPLES as EXAMPLE_FILES

MARKER = ".acldss-demo"  # what makes a folder a demo folder (and the only kind --reset removes)
DEFAULT_FOLDER = "var-demo"
USERNAME = "demo"
# (code, file under examples/): the examination of both knees, and a patient of the batch folder
EXAMPLES = (("P-001", "exam-both-knees.json"), ("P-201", "patients/P-201.json"))
# the demo's own database, queue and key: settings a real deployment's environment may name
FOREIGN_SETTINGS = ("ACLDSS_DATABASE_URL", "ACLDSS_QUEUE_URL", "ACLDSS_SECRET_KEY")
READY_WITHIN_S = 300.0  # the API processes import the engine first: ~15 s, more on a loaded machine
POLL_S = 3.0  # between reads of a job's status (each read is an audited access)
TOKEN_HOURS = 2.0  # the seeder's log-in: longer than a calibration's and a plan's time limits together
FINISHED = ("succeeded", "failed", "cancelled")


def demo_folder(path: str | Path, reset: bool = False) -> Path:
    """The demo's data folder, made (with its marker) if new; ``reset`` empties it first.
    A ValueError naming ``data-dir`` for the real data folder or any folder with files and
    no marker: the demo writes only where it made its own folder."""
    folder = Path(path).resolve()
    real = Path(os.environ.get("ACLDSS_DATA_DIR", "var")).resolve()
    if folder == real:
        raise ValueError(f"data-dir: {folder} is the data folder ACLDSS_DATA_DIR names (or the default ./var): "
                         "give the demo a folder of its own")
    marked = (folder / MARKER).is_file()
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"data-dir: {folder} is a file")
    if folder.is_dir() and any(folder.iterdir()) and not marked:
        raise ValueError(f"data-dir: {folder} holds files and is no demo folder (it has no {MARKER}): "
                         "give a new or empty folder")
    if reset and marked:
        shutil.rmtree(folder)
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    (folder / MARKER).write_text("made by acldss demo: --reset may delete this folder\n")
    return folder


def use_folder(folder: Path) -> list[str]:
    """Points this process's settings (and so every process the service starts) at the demo
    folder; the names of the settings it set aside."""
    from .config import settings

    os.environ["ACLDSS_DATA_DIR"] = str(folder)
    set_aside = [name for name in FOREIGN_SETTINGS if os.environ.pop(name, None) is not None]
    settings.cache_clear()
    return set_aside


def demo_clinician() -> tuple[int, str | None]:
    """The demo clinician's id, and the password when this call made the account (None when
    it was there already)."""
    from sqlalchemy import select

    from .db.accounts import create_user, password_problem
    from .db.migrate import upgrade
    from .db.models import Role, User
    from .db.session import new_session

    upgrade()
    with new_session() as session, session.begin():
        existing = session.scalar(select(User.id).where(User.username == USERNAME))
        if existing is not None:
            return existing, None
        password = secrets.token_urlsafe(12)  # 16 characters from 96 random bits
        while password_problem(password) is not None:
            password = secrets.token_urlsafe(12)
        return create_user(session, USERNAME, password, Role.CLINICIAN).id, password


def examples_folder(given: str | None = None) -> Path:
    """The example files: ``given``, else the package's own (resources.EXAMPLES)."""
    folder = Path(given) if given else EXAMPLE_FILES
    if all((folder / name).is_file() for _, name in EXAMPLES):
        return folder.resolve()
    wanted = ", ".join(name for _, name in EXAMPLES)
    raise ValueError(f"examples: no folder with {wanted} at {folder}: give --examples, the repository's examples/ folder")


@dataclass(frozen=True)
class ExamplePatient:
    """What the web app would send for one patient: the record, MRI lengths and tests."""

    code: str
    source: str
    record: dict
    mri: dict | None
    tests: list[dict]


def example_patients(folder: Path) -> list[ExamplePatient]:
    """The demo's patients from the example files, validated as the CLI reads them."""
    import json

    from .calibration.inputs import PatientIn, read_exam
    from .reports.batch import record_examination

    out = []
    for code, name in EXAMPLES:
        path = folder / name
        if name.startswith("patients/"):
            record = json.loads(path.read_text())
            patient = PatientIn.model_validate({k: record.get(k) for k in ("code", "birth_year", "sex", "height_m",
                                                                           "mass_kg", "injured_side")})
            exam = record_examination(patient, record)
        else:
            exam = read_exam(path)
            patient = PatientIn.model_validate(exam.patient.model_dump(by_alias=True) | {"code": code})
        out.append(ExamplePatient(code=patient.code, source=f"examples/{name}",
                                  record=patient.model_dump(mode="json", by_alias=True),
                                  mri=exam.mri.model_dump(mode="json", exclude_none=True) if exam.mri else None,
                                  tests=[t.model_dump(mode="json", exclude_none=True) for t in exam.tests]))
    return out


def seeding_token(user_id: int) -> str:
    """A log-in token of the demo clinician, made in the database as ``/auth/token`` makes
    one and audited alike: a later demo run seeds on without the password, never stored."""
    from .api.deps import audit
    from .api.security import new_token
    from .db.models import Token, TokenKind, User, now
    from .db.session import new_session

    token, digest = new_token("s")
    with new_session() as session, session.begin():
        row = Token(user_id=user_id, token_hash=digest, kind=TokenKind.SESSION,
                    expires_at=now() + timedelta(hours=TOKEN_HOURS))
        session.add(row)
        session.flush()
        audit(session, session.get(User, user_id), "create", "session", row.id)
    return token


class Seeder:
    """The example patients put in and calibrated and planned over the API, as the demo
    clinician: each step skipped where an earlier run did it (a patient by its code, a test
    by its kind and knee, a job that succeeded or is still queued or running)."""

    def __init__(self, client: httpx.Client, say: Callable[[str], None]):
        self.client, self.say = client, say

    def call(self, method: str, path: str, **kwargs) -> httpx.Response:
        response = self.client.request(method, path, **kwargs)
        if response.status_code >= 400:
            raise RuntimeError(f"{method} {path}: HTTP {response.status_code}: {response.text[:300]}")
        return response

    def patient(self, example: ExamplePatient) -> int:
        listed = self.call("GET", "/api/v1/patients", params={"code": example.code}).json()["items"]
        found = [p for p in listed if p["code"] == example.code]  # the search matches parts of codes too
        if found:
            pid = found[0]["id"]
        else:
            pid = self.call("POST", "/api/v1/patients", json=example.record).json()["id"]
            if example.mri:
                self.call("PUT", f"/api/v1/patients/{pid}/mri", json=example.mri)
        stored = self.call("GET", f"/api/v1/patients/{pid}/exam-tests", params={"limit": 500}).json()["items"]
        have = {(t["kind"], t["knee"]) for t in stored}
        for test in example.tests:
            if (test["kind"], test["knee"]) not in have:
                self.call("POST", f"/api/v1/patients/{pid}/exam-tests", json=test)
        return pid

    def job(self, pid: int, kind: str, body: dict) -> str | None:
        """The status URL of the patient's job of ``kind`` (``calibrations``, ``plans``) that
        succeeded or is under way, else of one submitted now; None if one succeeded."""
        jobs = self.call("GET", f"/api/v1/patients/{pid}/{kind}").json()["items"]
        if any(j["status"] == "succeeded" for j in jobs):
            return None
        pending = [j for j in jobs if j["status"] not in FINISHED]
        if pending:
            return f"/api/v1/jobs/{pending[0]['job_id']}"
        return self.call("POST", f"/api/v1/patients/{pid}/{kind}", json=body).json()["status_url"]

    def status(self, status_url: str | None) -> dict:
        return {"status": "succeeded"} if status_url is None else self.call("GET", status_url).json()

    def run(self, examples: list[ExamplePatient], app_url: str) -> bool:
        """Every example patient calibrated, and planned as soon as its calibration is done
        (the web app's default sweep); True when all are planned."""
        pids = {e.code: self.patient(e) for e in examples}
        sources = {e.code: e.source for e in examples}
        pending = {code: ("calibration", self.job(pid, "calibrations", {})) for code, pid in pids.items()}
        for code, (_, url) in pending.items():
            if url is not None:
                self.say(f"demo: {code}: calibrating the knee to its examination ({url})")
        planned = 0
        while pending:
            for code, (step, url) in list(pending.items()):
                job = self.status(url)
                if job["status"] not in FINISHED:
                    continue
                if job["status"] != "succeeded":
                    self.say(f"demo: {code}: the {step} {job['status']}: {job.get('error') or ''}")
                    del pending[code]
                elif step == "calibration":
                    pending[code] = ("plan", url := self.job(pids[code], "plans", {}))
                    if url is not None:
                        self.say(f"demo: {code}: planning the candidate grafts ({url})")
                else:
                    planned += 1
                    self.say(f"demo: {code} ({sources[code]}) is planned: {app_url}#/patients/{pids[code]}")
                    del pending[code]
            if pending:
                time.sleep(POLL_S)
        return planned == len(examples)


def wait_ready(base_url: str, within_s: float = READY_WITHIN_S) -> None:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{base_url}/readyz", timeout=5).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    raise RuntimeError(f"the service at {base_url} was not ready within {within_s:g} s")


def seed(base_url: str, app_url: str, user_id: int, examples: list[ExamplePatient], say: Callable[[str], None]) -> None:
    """Waits for the service, then seeds it; every failure said, none raised (a thread's)."""
    try:
        wait_ready(base_url)
        token = seeding_token(user_id)
        with httpx.Client(base_url=base_url, timeout=60, headers={"Authorization": f"Bearer {token}"}) as client:
            try:
                done = Seeder(client, say).run(examples, app_url)
            finally:
                client.post("/api/v1/auth/logout")
        if done:
            say(f"demo: ready: the example patients are planned; open {app_url} and log in as {USERNAME}")
    except Exception as err:  # noqa: BLE001 - the service goes on; the newcomer reads why the demo stopped
        say(f"demo: seeding stopped: {err}")


def seed_in_background(host: str, port: int, user_id: int, examples: list[ExamplePatient]) -> threading.Thread:
    """The seeding in a daemon thread of the serving process (it ends with the service)."""
    local = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
    base = f"http://{'[' + local + ']' if ':' in local else local}:{port}"

    def say(line: str) -> None:
        print(line, flush=True)

    thread = threading.Thread(target=seed, args=(base, f"http://{host}:{port}/", user_id, examples, say),
                              name="acldss-demo-seeding", daemon=True)
    thread.start()
    return thread
