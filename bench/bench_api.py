"""API latency and job throughput against a started server, on SQLite and on PostgreSQL.

    python bench/bench_api.py [--backend sqlite|postgresql|both]

Reads: one patient, 50 concurrent keep-alive connections from wrk (Debian's package, so
that the load generator does not take the server's CPU), 10 s, p50 and p99 latency.  Enqueue: 1000 simulation jobs POSTed by 10 clients; no
worker runs, so this is the cost of the job row, its audit row and the queue message.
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
from service import Service, environment, free_port, reset_postgres, reset_redis  # noqa: E402

PATIENT = {"code": "BENCH-1", "birth_year": 1990, "sex": "male", "height_m": 1.8, "mass_kg": 80.0,
           "injured_side": "right"}


def run(backend: str) -> None:
    if backend == "postgresql":
        reset_postgres()
        reset_redis()
    with tempfile.TemporaryDirectory() as tmp:
        svc = Service(environment(Path(tmp), backend), free_port())
        svc.serve(workers=0)
        try:
            client = svc.user("bench", "clinician")
            pid = client.post("/api/v1/patients", json=PATIENT).json()["id"]
            clients = [svc.login("bench") for _ in range(10)]
            out = subprocess.run(["wrk", "-t1", "-c50", "-d10s", "--latency", "-H",
                                  f"Authorization: {client.headers['Authorization']}",
                                  f"{svc.url}/api/v1/patients/{pid}"], capture_output=True, text=True, check=True).stdout
            percentiles = dict(re.findall(r"^\s+(50|99)%\s+(\S+)$", out, re.M))
            rate = re.search(r"Requests/sec:\s+(\S+)", out).group(1)
            body = {"model": "generic", "forces_n": [0, 89]}

            def enqueue(k):
                c = clients[k % 10]
                assert c.post(f"/api/v1/patients/{pid}/simulations", json=body).status_code == 202

            started = time.perf_counter()
            with ThreadPoolExecutor(10) as pool:
                list(pool.map(enqueue, range(1000)))
            enqueue_s = time.perf_counter() - started
        finally:
            svc.stop()
    print(f"{backend:10s} read a patient, 50 connections: p50 {percentiles['50']}, p99 {percentiles['99']} "
          f"(target p99 <= 50 ms), {rate} requests/s; 1000 jobs enqueued in {enqueue_s:5.2f} s (target <= 10 s)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=["sqlite", "postgresql", "both"], default="both")
    args = parser.parse_args()
    for backend in (["sqlite", "postgresql"] if args.backend == "both" else [args.backend]):
        run(backend)


if __name__ == "__main__":
    main()
