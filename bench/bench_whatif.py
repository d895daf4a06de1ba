"""What-if latency through the API: a started server (SQLite, one worker) calibrates and
plans a patient, then a client moves the tibial tunnel as a drag would, one position
after another, and the latency of each answer is timed (the first, which starts the
engine process and compiles the plan's knees, is reported apart); then the same over the
drag websocket.

    python bench/bench_whatif.py [--positions 40]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from service import Service, environment, free_port, wait_for  # noqa: E402

PATIENT = {"code": "BENCH-W", "birth_year": 1990, "sex": "male", "height_m": 1.8, "mass_kg": 80.0,
           "injured_side": "right"}
INJURED = {"device": "KT-1000", "flexion_deg": 25, "knee": "injured",
           "points": [{"force_n": f, "anterior_translation_mm": x}
                      for f, x in ((0, 0.0), (30, 3.2), (67, 6.4), (89, 7.6), (134, 9.6))]}
PLAN = {"options": {"bundles": ["single"], "tibial_offsets_mm": [[0, 0]], "tensions": [{"pretension_n": 40}]}}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--positions", type=int, default=40)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        svc = Service(environment(Path(tmp), "sqlite"), free_port())
        svc.serve(workers=1)
        try:
            client = svc.user("bench", "clinician")
            pid = client.post("/api/v1/patients", json=PATIENT).json()["id"]
            client.post(f"/api/v1/patients/{pid}/lachman-tests", json=INJURED)
            wait_for(client, client.post(f"/api/v1/patients/{pid}/calibrations", json={"starts": 2}).json()["status_url"])
            plan = wait_for(client, client.post(f"/api/v1/patients/{pid}/plans", json=PLAN).json()["status_url"])
            url = f"/api/v1/patients/{pid}/plans/{plan['id']}/what-if"
            latencies = []
            for k in range(args.positions + 1):  # a drag in a circle of 4 mm around the footprint
                angle = 2 * math.pi * k / args.positions
                started = time.perf_counter()
                answer = client.post(url, json={"tibial_offset_mm": [4 * math.cos(angle), 4 * math.sin(angle)]},
                                     timeout=300)
                latencies.append(time.perf_counter() - started)
                assert answer.status_code == 200, answer.text
            live = _over_the_websocket(svc, client, pid, plan["id"], args.positions)
        finally:
            svc.stop()
    first, rest = latencies[0], np.array(latencies[1:]) * 1e3
    print(f"what-if through the API, {len(rest)} positions: p50 {np.percentile(rest, 50):.0f} ms, "
          f"p95 {np.percentile(rest, 95):.0f} ms (target p95 <= 100 ms); the first (engine start, knees compiled) "
          f"{first:.1f} s")
    print(f"what-if over the drag websocket, {len(live)} positions one after another: p50 "
          f"{np.percentile(live, 50):.0f} ms, p95 {np.percentile(live, 95):.0f} ms")


def _over_the_websocket(svc, client, pid: int, plan_id: str, positions: int) -> np.ndarray:
    """Each position sent once the previous answer is in (a hand that waits for the screen)."""
    from websockets.sync.client import connect

    latencies = []
    with connect(f"ws://127.0.0.1:{svc.port}/api/v1/patients/{pid}/plans/{plan_id}/what-if/live") as socket:
        socket.send(json.dumps({"token": client.headers["Authorization"].split()[1]}))
        for k in range(positions):
            angle = 2 * math.pi * k / positions
            started = time.perf_counter()
            socket.send(json.dumps({"seq": k, "position": {"tibial_offset_mm": [3 * math.cos(angle),
                                                                                  3 * math.sin(angle)]}}))
            answer = json.loads(socket.recv(timeout=300))
            latencies.append(time.perf_counter() - started)
            assert answer["seq"] == k and "candidate" in answer, answer
    return np.array(latencies) * 1e3


if __name__ == "__main__":
    main()
