"""Engine speed, single process: prints each figure against the engine-speed issue's
target (best of several runs: this machine's other load only ever adds time).

    python bench/bench_engine.py
"""

from __future__ import annotations

import time

import numpy as np
from acldss.knee.equilibrium import unloaded_pose
from acldss.knee.forces import Workspace, evaluate
from acldss.knee.model import load_model
from acldss.planning import knees_for, simulate
from acldss.planning.candidates import PlanOptions, Pretension
from acldss.planning.graft import reconstructed
from acldss.protocols.flexion import passive_flexion
from acldss.protocols.lachman import lachman, lachman_load


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times), float(np.median(times))


def main():
    knee = load_model()
    q = unloaded_pose(knee, np.radians(25.0))
    load = lachman_load(knee, 89.0)
    for _ in range(200):
        evaluate(knee, q, load=load)
    n = 2000
    t = time.perf_counter()
    for _ in range(n):
        evaluate(knee, q, load=load)
    residual = (time.perf_counter() - t) / n
    one, batch = Workspace(knee, 1), Workspace(knee, 6)
    one.q[:], batch.q[:] = q, q
    t = time.perf_counter()
    for _ in range(n):
        one.evaluate(False, load)
    in_workspace = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for _ in range(n):
        batch.evaluate(False, load)
    jacobian = (time.perf_counter() - t) / n

    static = best_of(lambda: lachman(knee, 25.0, solver="static"), 10)
    dynamic_ramp = best_of(lambda: lachman(knee, 25.0, [0.0, 134.0], solver="dynamic", hold_s=0.0), 3)
    dynamic_levels = best_of(lambda: lachman(knee, 25.0, solver="dynamic"), 2)
    sweep = best_of(lambda: passive_flexion(knee, 80.0, 0.0, 1.0), 5)
    injured, intact = knees_for(knee)
    graft = PlanOptions(bundles=["single"], tibial_offsets_mm=[[0.0, 0.0]],
                        tensions=[Pretension(pretension_n=40.0)]).candidates()[0]
    candidate = best_of(lambda: simulate(reconstructed(injured, intact, graft), 25.0), 5)

    faces = len(knee.contact.areas)
    print(f"knee: {knee.n_bundles} bundles, {len(knee.muscles.names)} muscles, {faces} contact faces")
    print(f"equilibrium residual, one pose          {in_workspace * 1e6:8.1f} us   (target <= 100 us; "
          "in a solver's workspace)")
    print(f"  the same through evaluate()           {residual * 1e6:8.1f} us   (allocates, returns every state)")
    print(f"  six poses in one batch (a Jacobian)   {jacobian * 1e6:8.1f} us")
    print(f"quasi-static Lachman, 6 levels           {static[0] * 1e3:8.1f} ms   (target <= 3 ms, aim 1 ms; "
          f"median {static[1] * 1e3:.1f})")
    print(f"dynamic Lachman, settle + 1 s ramp       {dynamic_ramp[0]:8.3f} s    (target <= 0.08 s, aim 0.03 s)")
    print(f"dynamic Lachman, 6 levels held to rest   {dynamic_levels[0]:8.3f} s")
    print(f"passive flexion sweep, 81 angles         {sweep[0] * 1e3:8.1f} ms")
    print(f"one candidate (tension the graft, 91-angle sweep, Lachman) {candidate[0] * 1e3:6.1f} ms   "
          f"(target <= 15 ms; median {candidate[1] * 1e3:.1f})")
    print(f"dynamic / static Lachman                 {dynamic_ramp[0] / static[0]:8.1f} x")


if __name__ == "__main__":
    main()
