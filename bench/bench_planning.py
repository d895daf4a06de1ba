"""The default planning sweep on the generic knee: 9 tibial positions x single/double
bundle x 4 pretensions = 72 candidates, each with its flexion sweep (91 angles, 90 deg to
extension: the criterion's 0-80 and the activities' range), a 6-level Lachman and both
activities, on all cores, no cache.

    python bench/bench_planning.py [--workers 2]
"""

from __future__ import annotations

import argparse
import time

from acldss.knee.model import load_model
from acldss.planning import knees_for, plan, simulate


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    injured, intact = knees_for(load_model())
    simulate(intact, 25.0)  # compile the kernels before timing
    started = time.perf_counter()
    one = simulate(injured, 25.0)
    single = time.perf_counter() - started
    started = time.perf_counter()
    result = plan(injured, intact, workers=args.workers)
    wall = time.perf_counter() - started
    n = len(result.candidates)
    print(f"default plan: {n} candidates (+ intact and ACL-deficient references) in {wall:.1f} s "
          f"(target <= 30 s, aim <= 10 s); {wall / n * 1e3:.0f} ms per candidate over the workers")
    print(f"  one candidate's simulations, one core: {single * 1e3:.0f} ms "
          f"({len(one.flexion_deg)}-angle sweep and a {len(one.lachman.force_n)}-level Lachman)")
    print(f"  failed: {len(result.failed)}")


if __name__ == "__main__":
    main()
