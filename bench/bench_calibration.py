"""A full calibration, as a surgeon's request runs it: 8 starts, 6 load levels, both cores;
then the whole examination's joint fit and what each examination identifies.

    python bench/bench_calibration.py [--starts 8] [--workers 2]

The patient is synthetic: the generic knee with its bundles perturbed (fixed seed), 0.3 mm
of noise on each translation and 1 deg on each rotation (``calibration/synthetic.py``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from acldss.calibration import calibrate, calibrate_exam
from acldss.calibration.inputs import LachmanTest, Patient
from acldss.calibration.synthetic import perturbed_knee, synthetic_examination
from acldss.knee.model import acl_deficient, load_model, with_bundle_parameters
from acldss.protocols.lachman import lachman

FORCES = (0.0, 30.0, 67.0, 89.0, 100.0, 134.0)
AP = ("lachman", "anterior_drawer")
EXAMS = {  # label: tests, knees
    "injured Lachman": (("lachman",), ("injured",)),
    "Lachman, both knees": (("lachman",), ("injured", "contralateral")),
    "Lachman + anterior drawer, both knees": (AP, ("injured", "contralateral")),
    "+ posterior drawer": (AP + ("posterior_drawer",), ("injured", "contralateral")),
    "+ varus and valgus": (AP + ("posterior_drawer", "varus_stress", "valgus_stress"), ("injured", "contralateral")),
    "+ internal and external rotation (all 7)": (AP + ("posterior_drawer", "varus_stress", "valgus_stress",
                                                      "internal_rotation", "external_rotation"),
                                                 ("injured", "contralateral")),
}


def patient_curve(knee, seed=4):
    deficient = acl_deficient(knee)
    rng = np.random.default_rng(seed)
    names = deficient.bundles.names
    truth = with_bundle_parameters(deficient, names, deficient.bundles.stiffness * rng.uniform(0.7, 1.4, len(names)),
                                   deficient.reference_strain + rng.uniform(-0.03, 0.03, len(names)))
    curve = lachman(truth, 25.0, list(FORCES)).translations_mm()
    return [0.0 if f == 0 else max(0.0, c + rng.normal(0.0, 0.3)) for f, c in zip(FORCES, curve, strict=True)]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=8)
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    knee = load_model()
    test = LachmanTest(points=[{"force_n": f, "anterior_translation_mm": x}
                               for f, x in zip(FORCES, patient_curve(knee), strict=True)])
    patient = Patient(height_m=1.78, mass_kg=78.3, side="right")
    started = time.perf_counter()
    result = calibrate(knee.spec, patient, test, starts=args.starts, workers=args.workers)
    wall = time.perf_counter() - started
    s = result.summary()
    per_start = [f"{r.evaluations} ({r.stop})" for r in result.fit.starts]
    print(f"full calibration, {s.starts} starts, {len(FORCES)} load levels: {wall:.1f} s wall "
          f"(target <= 20 s, aim <= 5 s)")
    print(f"  fit (all starts, in parallel processes)  {s.elapsed_s:.1f} s")
    print(f"  model evaluations                        {s.evaluations} (per start: {', '.join(per_start)})")
    print(f"  per evaluation, one core                 {s.elapsed_s / s.evaluations * 1e3 * 2:.1f} ms "
          "(six-level quasi-static Lachman, warm-started)")
    print(f"  fit RMS {s.rms_mm:.3f} mm; near-optimal starts {s.near_optimal}; "
          f"unidentifiable {len(s.unidentifiable)} of {len(s.identifiable) + len(s.unidentifiable)}")
    print(f"  dynamic check at the optimum: max difference {s.dynamic_check.max_difference_mm:.3f} mm")
    exams(knee, args)


def exams(knee, args):
    """Each examination of one synthetic patient: the joint fit's cost and what it identifies."""
    truth = perturbed_knee(knee)
    print(f"\nwhole examination, joint fit of both knees ({args.starts} starts):")
    print(f"  {'examination':42s} {'tests':>5s} {'time s':>7s} {'evals':>6s} {'RMS mm':>7s} {'RMS deg':>8s} "
          f"{'identifiable':>12s}  which")
    for label, (kinds, knees) in EXAMS.items():
        exam = synthetic_examination(truth, kinds, knees, seed=2)
        started = time.perf_counter()
        s = calibrate_exam(knee.spec, exam, starts=args.starts, workers=args.workers).summary()
        wall = time.perf_counter() - started
        total = len(s.identifiable) + len(s.unidentifiable)
        deg = f"{s.rms_deg:8.2f}" if s.rms_deg is not None else f"{'-':>8s}"
        which = ", ".join(n.replace(".reference_strain", " slack").replace(".stiffness_n", " k") for n in s.identifiable)
        print(f"  {label:42s} {len(exam.tests):5d} {wall:7.1f} {s.evaluations:6d} {s.rms_mm:7.2f} {deg} "
              f"{len(s.identifiable):5d} of {total:2d}  {which}")


if __name__ == "__main__":
    main()
