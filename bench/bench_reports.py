"""A batch of synthetic patients on this machine: each calibrated (8 starts), planned (the
default 72 candidates) and reported (PDF and HTML), over all cores.

    python bench/bench_reports.py [--patients 100] [--workers 2]
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

import numpy as np
from acldss.knee.model import acl_deficient, load_model
from acldss.protocols.lachman import lachman
from acldss.reports.batch import run_batch

FORCES = [0, 30, 67, 89, 134]


def cohort(path: Path, count: int) -> None:
    curve = [p.anterior_translation_mm for p in lachman(acl_deficient(load_model()), 25.0, FORCES).points]
    rng = np.random.default_rng(0)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["code", "birth_year", "sex", "height_m", "mass_kg", "injured_side", "knee", "device",
                         "flexion_deg", "force_n", "anterior_translation_mm"])
        for i in range(count):
            scale, height = rng.uniform(0.85, 1.2), rng.uniform(1.55, 1.95)
            for force, x in zip(FORCES, curve, strict=True):
                writer.writerow([f"B{i:04d}", 1980 + i % 30, "female" if i % 2 else "male", round(height, 2),
                                 round(25 * height ** 2, 1), "left" if i % 3 else "right", "injured", "KT-1000", 25,
                                 force, round(x * scale, 2)])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--patients", type=int, default=100)
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / "cohort.csv"
        cohort(source, args.patients)
        started = time.perf_counter()
        rows = run_batch(source, Path(tmp) / "out", workers=args.workers)
        wall = time.perf_counter() - started
    ok = sum(r.status == "ok" for r in rows)
    print(f"{args.patients} patients ({ok} reported) in {wall / 60:.1f} min (target <= 10 min, aim <= 3 min); "
          f"{wall / args.patients:.1f} s per patient over the workers")


if __name__ == "__main__":
    main()
