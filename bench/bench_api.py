"""API latency and job throughput against a started server, on SQLite and on PostgreSQL.

    python bench/bench_api.py [--backend sqlite|postgresql|both] [--only reads|batch]
                              [--batch-workers 1,2,4] [--batch-patients 16]

Reads: one patient, 50 concurrent keep-alive connections from wrk (Debian's package, so
that the load generator does not take the server's CPU), 10 s, p50 and p99 latency.
Enqueue: 1000 simulation jobs POSTed by 10 clients; no worker runs, so this is the cost of
the job row, its audit row and the outbox round.  Reads while a batch runs (PostgreSQL and
Redis): the same wrk load while two workers report a 100-patient batch.  Batch throughput
(PostgreSQL and Redis): a batch of small report jobs drained by 1, 2, 4 worker processes;
patients per minute, and per worker.  Closed-loop load obeys Little's law: with 50
connections, p50 is at least 50 / (requests per second).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from service import INJURED, Service, environment, free_port, reset_postgres, reset_redis  # noqa: E402

PATIENT = {"code": "BENCH-1", "birth_year": 1990, "sex": "male", "height_m": 1.8, "mass_kg": 80.0,
           "injured_side": "right"}
SMALL_OPTIONS = {"bundles": ["single"], "tibial_offsets_mm": [[0, 0], [-5, 0]], "tensions": [{"pretension_n": 40}]}


API_UP_S = 20.0  # /readyz answers once one API process serves; the other is importing the engine meanwhile


def wrk(svc: Service, client, pid: int, seconds: int = 10) -> str:
    out = subprocess.run(["wrk", "-t1", "-c50", f"-d{seconds}s", "--latency", "-H",
                          f"Authorization: {client.headers['Authorization']}", f"{svc.url}/api/v1/patients/{pid}"],
                         capture_output=True, text=True, check=True).stdout
    percentiles = dict(re.findall(r"^\s+(50|99)%\s+(\S+)\s*$", out, re.M))
    rate = re.search(r"Requests/sec:\s+(\S+)", out).group(1)
    errors = re.search(r"Non-2xx or 3xx responses: (\d+)", out)
    if len(percentiles) < 2:
        raise RuntimeError(f"wrk's output has no latency distribution:\n{out}")
    return (f"p50 {percentiles['50']}, p99 {percentiles['99']}, {rate} requests/s"
            + (f" ({errors.group(1)} answers not 2xx)" if errors else ""))


def fresh(backend: str) -> None:
    if backend == "postgresql":
        reset_postgres()
        reset_redis()


def reads_and_enqueue(backend: str) -> None:
    fresh(backend)
    with tempfile.TemporaryDirectory() as tmp:
        svc = Service(environment(Path(tmp), backend), free_port())
        svc.serve(workers=0)
        try:
            client = svc.user("bench", "clinician")
            pid = client.post("/api/v1/patients", json=PATIENT).json()["id"]
            time.sleep(API_UP_S)
            wrk(svc, client, pid, seconds=3)  # warm: pools filled, statements compiled
            reads = wrk(svc, client, pid)
            clients = [svc.login("bench") for _ in range(10)]
            body = {"model": "generic", "forces_n": [0, 89]}

            def enqueue(k):
                assert clients[k % 10].post(f"/api/v1/patients/{pid}/simulations", json=body).status_code == 202

            started = time.perf_counter()
            with ThreadPoolExecutor(10) as pool:
                list(pool.map(enqueue, range(1000)))
            enqueue_s = time.perf_counter() - started
        finally:
            svc.stop()
    print(f"{backend:10s} read a patient, 50 connections: {reads} (target p99 <= 20 ms); "
          f"1000 jobs enqueued in {enqueue_s:5.2f} s (target <= 2 s)", flush=True)


def batch_of(count: int) -> dict:
    return {"patients": [{**PATIENT, "code": f"B-{i:03d}", "lachman_tests": [INJURED]} for i in range(count)],
            "starts": 2, "options": SMALL_OPTIONS}


def wait_batch(client, url: str, timeout_s: float = 3600) -> dict:
    deadline = time.monotonic() + timeout_s
    while not (batch := client.get(url).json())["done"]:
        assert time.monotonic() < deadline, batch
        time.sleep(0.5)
    return batch


WORKER_START_S = 15.0  # an idle worker process is up (imports, compiled kernels loaded) well within this


def batch_throughput(workers: int, patients: int) -> float:
    """Patients per minute: ``workers`` worker processes (each its own, as on separate
    machines) started and given time to come up, then the batch posted and timed until
    done; a worker's start-up is not the batch's throughput."""
    fresh("postgresql")
    with tempfile.TemporaryDirectory() as tmp:
        svc = Service(environment(Path(tmp), "postgresql"), free_port())
        svc.serve(workers=0)
        try:
            client = svc.user("bench", "clinician")
            for _ in range(workers):
                svc.start("worker", "--workers", "1")
            time.sleep(WORKER_START_S)
            started = time.perf_counter()
            url = client.post("/api/v1/reports/batch", json=batch_of(patients)).json()["status_url"]
            batch = wait_batch(client, url)
            elapsed = time.perf_counter() - started
            assert all(r["status"] == "ok" for r in batch["rows"]), batch["rows"]
        finally:
            svc.stop()
    return patients / elapsed * 60.0


def reads_during_batch() -> None:
    fresh("postgresql")
    with tempfile.TemporaryDirectory() as tmp:
        svc = Service(environment(Path(tmp), "postgresql"), free_port())
        svc.serve(workers=2)
        try:
            client = svc.user("bench", "clinician")
            pid = client.post("/api/v1/patients", json=PATIENT).json()["id"]
            time.sleep(API_UP_S)
            url = client.post("/api/v1/reports/batch", json=batch_of(100)).json()["status_url"]
            time.sleep(5.0)  # the workers busy
            reads = wrk(svc, client, pid)
            done = client.get(url).json()["finished"]
        finally:
            svc.stop()
    print(f"postgresql read a patient while two workers report a 100-patient batch: {reads} "
          f"(target p99 <= 50 ms; {done} patients finished meanwhile)", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=["sqlite", "postgresql", "both"], default="both")
    parser.add_argument("--batch-workers", default="1,2,4", help="worker processes to drain the batch with")
    parser.add_argument("--batch-patients", type=int, default=16)
    parser.add_argument("--only", choices=["reads", "batch"], help="reads and enqueueing only, or the batch figures only")
    args = parser.parse_args()
    if args.only != "batch":
        for backend in (["sqlite", "postgresql"] if args.backend == "both" else [args.backend]):
            reads_and_enqueue(backend)
    if args.only == "reads":
        return
    reads_during_batch()
    rates = {}
    for workers in (int(w) for w in args.batch_workers.split(",") if w):
        rates[workers] = batch_throughput(workers, args.batch_patients)
        print(f"batch of {args.batch_patients} patients, {workers} worker process(es): {rates[workers]:5.1f} "
              f"patients/min, {rates[workers] / workers:5.1f} per worker; "
              f"{rates[workers] / rates[min(rates)]:4.2f}x the {min(rates)}-worker rate", flush=True)


if __name__ == "__main__":
    main()
