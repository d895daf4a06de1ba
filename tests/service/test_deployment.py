"""Safe deployment defaults: the compose file's secrets, Redis password and loopback-only
API, the image's non-root user and ignore file, the data folder's modes on a started
server, and queue messages as JSON rather than pickle."""

import os
import pickle
import signal
import stat
import time
from pathlib import Path

import pytest
import yaml
from acldss.jobs.queue import HUEY, execute
from acldss.jobs.serializer import JsonSerializer
from acldss.process_tree import alive, descendants
from paths import ROOT
from service import INJURED, PATIENT, Service, environment, free_port, patient_of, wait_for


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_takes_every_secret_from_the_environment(compose):
    text = (ROOT / "docker-compose.yml").read_text()
    for name in ("ACLDSS_SECRET_KEY", "ACLDSS_POSTGRES_PASSWORD", "ACLDSS_REDIS_PASSWORD"):
        assert f"${{{name}:?" in text  # compose refuses to start without it
    assert compose["services"]["postgres"]["environment"]["POSTGRES_PASSWORD"].startswith("${ACLDSS_POSTGRES_PASSWORD:?")
    assert "--requirepass" in compose["services"]["redis"]["command"]
    assert ":acldss@" not in text  # no literal database password


def test_compose_publishes_the_api_on_loopback_and_runs_the_tested_commands(compose):
    api, worker = compose["services"]["api"], compose["services"]["worker"]
    assert all(str(port).startswith("127.0.0.1:") for port in api["ports"])
    # the commands tests/service.py starts natively
    assert api["command"][:2] == ["acldss", "serve"] and api["command"][-2:] == ["--workers", "0"]
    assert worker["command"][:2] == ["acldss", "worker"]


def test_the_image_runs_unprivileged_and_leaves_the_data_folder_out():
    dockerfile = (ROOT / "Dockerfile").read_text().splitlines()
    users = [line.split()[1] for line in dockerfile if line.startswith("USER ")]
    assert users and users[-1] not in ("root", "0")
    ignored = (ROOT / ".dockerignore").read_text().splitlines()
    assert "var/" in ignored and ".git/" in ignored


def test_the_data_folder_is_the_services_alone(tmp_path):
    data = tmp_path / "data"
    svc = Service(environment(data, "sqlite"), free_port())
    svc.serve(workers=1)
    try:
        client = svc.user("dr-modes", "clinician")
        pid = patient_of(client, PATIENT)["id"]
        assert client.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED).status_code == 201
    finally:
        svc.stop()
    assert stat.S_IMODE(data.stat().st_mode) == 0o700
    for name in ("acldss.db", "queue.db", "secret_key"):
        assert stat.S_IMODE((data / name).stat().st_mode) == 0o600, name


def test_queue_messages_are_json_and_pickle_is_refused():
    serializer = JsonSerializer()
    task = execute.s("0123456789abcdef")
    message = HUEY._registry.create_message(task)
    data = serializer.serialize(message)
    assert data.startswith(b"{") and b"0123456789abcdef" in data
    assert serializer.deserialize(data) == message
    assert isinstance(HUEY.serializer, JsonSerializer)
    with pytest.raises(ValueError):  # a pickle is not JSON: never unpickled
        serializer.deserialize(pickle.dumps(message))


def command_line(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""  # gone meanwhile


def test_sigterm_to_serve_stops_every_process_it_started(start_service):
    """SIGTERM to serve's own process (not its group, as a service manager or a kill <pid>
    sends it): its worker, the worker's job processes and the API processes all stop."""
    svc = start_service("sigterm", workers=1, api_workers=1)
    serve = svc.processes[-1]
    client = svc.user("dr-sigterm", "clinician")
    pid = patient_of(client, PATIENT)["id"]
    assert client.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED).status_code == 201
    job = client.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 24}).json()  # seconds of work
    wait_for(client, job["status_url"], until=("running",))
    started = descendants(serve.pid)
    assert any(b"worker" in command_line(p) for p in started)
    os.kill(serve.pid, signal.SIGTERM)
    serve.wait(timeout=60)
    deadline = time.monotonic() + 30
    while [pid for pid in started if alive(pid)]:
        assert time.monotonic() < deadline, f"still running: {[pid for pid in started if alive(pid)]}"
        time.sleep(0.1)


def test_stopping_does_not_wait_out_the_grace_for_a_process_that_ignores_sigterm():
    """serve's own resource tracker ignores SIGTERM: serve's stop waited the whole 30 s grace
    for it on every stop, then killed it all the same."""
    import subprocess
    import sys
    import threading

    from acldss.process_tree import ignores_sigterm, stop_all

    deaf = subprocess.Popen([sys.executable, "-c", "import signal, sys; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                             "print('ready', flush=True); sys.stdin.read()"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    hearing = subprocess.Popen([sys.executable, "-c", "import sys; print('ready', flush=True); sys.stdin.read()"],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert deaf.stdout.readline() == hearing.stdout.readline() == "ready\n"
        assert ignores_sigterm(deaf.pid) and not ignores_sigterm(hearing.pid)
        stopping = threading.Thread(target=stop_all, args=([deaf.pid, hearing.pid],), kwargs={"grace_s": 3600})
        stopping.start()
        assert deaf.wait(timeout=60) == -signal.SIGKILL and hearing.wait(timeout=60) == -signal.SIGTERM
        stopping.join(timeout=60)
        assert not stopping.is_alive()  # it returned long before the hour's grace
    finally:
        for process in (deaf, hearing):
            process.kill()
            process.wait()
