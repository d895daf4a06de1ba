"""Viewer speed on the server: opening the default plan (72 candidates) and the scene update
for a new candidate or flexion angle.

    python bench/bench_viewer.py
"""

from __future__ import annotations

import time

import numpy as np
from acldss.knee.model import load_model
from acldss.planning import knees_for, plan
from acldss.viewer.app import PlanViewer


def main():
    result = plan(*knees_for(load_model()))
    started = time.perf_counter()
    viewer = PlanViewer(result, port=0)
    opened = time.perf_counter() - started
    ids = [c.id for c in result.candidates]
    switches, poses = [], []
    try:
        for k, candidate in enumerate(ids[:24]):
            t = time.perf_counter()
            viewer.select(candidate)
            switches.append(time.perf_counter() - t)
            t = time.perf_counter()
            viewer.pose(float(5 + 3 * k % 75))
            poses.append(time.perf_counter() - t)
    finally:
        viewer.stop()
    print(f"open a plan of {len(ids)} candidates: {opened:.2f} s (target <= 2 s)")
    print(f"switch candidate: median {np.median(switches) * 1e3:.1f} ms, max {max(switches) * 1e3:.1f} ms; "
          f"new flexion angle: median {np.median(poses) * 1e3:.1f} ms, max {max(poses) * 1e3:.1f} ms "
          "(target <= 50 ms)")


if __name__ == "__main__":
    main()
