"""acldss against OpenSim 4.5 on the same knee, in one process (needs the [opensim] extra).

    python bench/bench_vs_opensim.py [--step 10]

Exports the generic knee (and its ACL-deficient variant) to .osim, then runs in both:
the Lachman test at 25 deg (settle 0.5 s, then one 1 s ramp to 134 N, read as the force
passes each level) and passive flexion 80 -> 0 deg (acldss: quasi-static; OpenSim: a
prescribed sweep at 20 deg/s, since it has no quasi-static solver for this knee).
Integrators at matched accuracy: acldss BDF rtol 1e-4, OpenSim accuracy 1e-4.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from acldss.knee.model import acl_deficient, load_model
from acldss.opensim.export import export_osim
from acldss.opensim.simulate import OpenSimKnee
from acldss.protocols.flexion import passive_flexion
from acldss.protocols.lachman import lachman

FORCES = [0.0, 30.0, 67.0, 89.0, 100.0, 134.0]


def timed(fn):
    started = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - started


def forces_row(names, ours, theirs):
    return "  ".join(f"{n} {ours[n]:6.1f}/{theirs[n]:6.1f}" for n in names)


def compare_lachman(label, model, folder):
    osim = OpenSimKnee(model, export_osim(model, folder / f"{label}.osim")[0])
    theirs, t_osim = timed(lambda: osim.lachman(25.0, FORCES))
    ours, t_dyn = timed(lambda: lachman(model, 25.0, FORCES, solver="dynamic", hold_s=0.0).model_dump())
    static, t_static = timed(lambda: lachman(model, 25.0, FORCES).model_dump())
    print(f"\nLachman at 25 deg, {label}: anterior translation (mm)")
    print(" force N   acldss dyn   OpenSim    diff    acldss static")
    for o, t, s in zip(ours["points"], theirs["points"], static["points"], strict=True):
        a, b = o["anterior_translation_mm"], t["anterior_translation_mm"]
        print(f"{o['force_n']:8.0f} {a:12.3f} {b:9.3f} {a - b:7.3f} {s['anterior_translation_mm']:12.3f}")
    print("bundle forces N, acldss dyn / OpenSim:")
    for o, t in zip(ours["points"], theirs["points"], strict=True):
        mine = {n: v["force_n"] for n, v in o["ligaments"].items()}
        print(f"{o['force_n']:6.0f} N  {forces_row(model.bundles.names, mine, t['bundle_forces_n'])}")
    print(f"wall time: acldss dynamic {t_dyn:.3f} s, OpenSim forward {t_osim:.3f} s "
          f"(OpenSim / acldss = {t_osim / t_dyn:.2f}); acldss quasi-static {t_static * 1e3:.1f} ms "
          f"(OpenSim / acldss static = {t_osim / t_static:.1f})")


def compare_flexion(model, folder, step):
    osim = OpenSimKnee(model, export_osim(model, folder / "flexion.osim")[0])
    theirs, t_osim = timed(lambda: osim.passive_flexion(80.0, 0.0, step))
    ours, t_ours = timed(lambda: passive_flexion(model, 80.0, 0.0, step).model_dump())
    print("\npassive flexion 80 -> 0 deg: anterior translation (mm), internal rotation (deg)")
    print("flex deg  acldss ant  OpenSim    diff   acldss rot  OpenSim    diff")
    for o, t in zip(ours["points"], theirs["points"], strict=True):
        ant, rot = t["q"][0] * 1e3, np.degrees(t["q"][5])
        print(f"{o['flexion_deg']:8.0f} {o['anterior_translation_mm']:11.2f} {ant:8.2f} "
              f"{o['anterior_translation_mm'] - ant:7.2f} {o['internal_rotation_deg']:11.2f} {rot:8.2f} "
              f"{o['internal_rotation_deg'] - rot:7.2f}")
    print("bundle forces N, acldss / OpenSim:")
    for o, t in zip(ours["points"], theirs["points"], strict=True):
        mine = {n: v["force_n"] for n, v in o["ligaments"].items()}
        print(f"{o['flexion_deg']:4.0f} deg  {forces_row(model.bundles.names, mine, t['bundle_forces_n'])}")
    print(f"wall time: acldss quasi-static {t_ours * 1e3:.1f} ms, OpenSim sweep {t_osim:.3f} s "
          f"(OpenSim / acldss = {t_osim / t_ours:.1f})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=10.0, help="flexion step, deg")
    step = parser.parse_args().step
    knee = load_model()
    lachman(knee, 25.0, [0, 30])  # load the compiled kernels (both solvers') before timing
    lachman(knee, 25.0, [0, 30], solver="dynamic", hold_s=0.0, settle_s=0.05, ramp_s=0.05)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        compare_lachman("intact", knee, folder)
        compare_lachman("ACL-deficient", acl_deficient(knee), folder)
        compare_flexion(knee, folder, step)


if __name__ == "__main__":
    main()
