"""Calibrate and plan ACL-deficient patients from 6 to 22 mm at 134 N, 1.50-2.00 m, both
sides (the cases and curve family of tests/test_patient_range.py), on the generic (anatomic) knee
unless --model says otherwise: per case the fit's RMS and the plan's scored candidates,
or the refusal's words.

    python bench/patient_range.py [--model PATH] [--starts 4]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from acldss.calibration import calibrate  # noqa: E402
from acldss.calibration.fit import LaxityOutOfRange  # noqa: E402
from acldss.calibration.inputs import LachmanTest, Patient  # noqa: E402
from acldss.knee.errors import ConvergenceError  # noqa: E402
from acldss.knee.model import compile_model, load_model  # noqa: E402
from acldss.knee.schema import DEFAULT_MODEL  # noqa: E402
from acldss.planning import plan  # noqa: E402
from test_patient_range import CASES, OPTIONS, STARTS, deficient_curve  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_MODEL), help="default: the generic (anatomic) knee")
    parser.add_argument("--starts", type=int, default=STARTS)
    args = parser.parse_args()
    knee = load_model(args.model)
    for laxity, height, side in CASES:
        started = time.perf_counter()
        patient = Patient(height_m=height, mass_kg=24.0 * height ** 2, side=side)
        try:
            fitted = calibrate(knee.spec, patient, LachmanTest(points=deficient_curve(laxity)), starts=args.starts)
            planned = plan(compile_model(fitted.injured), compile_model(fitted.intact_twin), OPTIONS)
            said = (f"fit RMS {fitted.fit.rms_mm:.2f} mm, {len(planned.candidates)} of "
                    f"{len(OPTIONS.candidates())} candidates scored")
        except LaxityOutOfRange as err:
            said = f"refused: {err}"
        except ConvergenceError as err:
            said = f"FAILED: {err}"
        print(f"{laxity:4.0f} mm {height:.2f} m {side:5s} {said} ({time.perf_counter() - started:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
