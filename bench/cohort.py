"""The shape model's 20 cohort knees built by the measured knee's path (the mean's nodes on
each knee's own meshes, the generic knee's body, joint and muscles), each through the
laxity tests and the pivot shift, intact and ACL-deficient, each with the generic measured
knee's identified strain offsets and menisci (bench/identify.py); the spread over the cohort
beside the mean knee's.  A knee that gives way under a protocol is counted and named.

    python bench/cohort.py [--knees S001,S002,...] [--shape-model FOLDER]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from acldss.knee.equilibrium import ConvergenceError
from acldss.knee.measured import load_measured_knee, mesh_files, shape_model_folder
from acldss.knee.measured_spec import measured_spec
from acldss.knee.model import acl_deficient, compile_model
from acldss.knee.schema import DEFAULT_MODEL, load_spec
from acldss.protocols.identification import with_offsets
from acldss.protocols.lachman import lachman
from acldss.protocols.pivot_shift import pivot_shift
from acldss.protocols.stress import simulate

COHORT = [f"S{k:03d}" for k in range(1, 21)]
MEASURED_MODEL = DEFAULT_MODEL.with_name("measured.toml")
FIGURES = {  # name: (what it runs, what it reads)
    "lachman 25 deg, 134 N (mm)": lambda knee: lachman(knee, 25.0).at(134.0),
    "anterior drawer 90 deg, 134 N (mm)": lambda knee: simulate(knee, "anterior_drawer").points[-1].reading,
    "valgus 30 deg, 10 N m (deg)": lambda knee: simulate(knee, "valgus_stress").points[-1].reading,
    "varus 30 deg, 10 N m (deg)": lambda knee: simulate(knee, "varus_stress").points[-1].reading,
    "internal rotation 30 deg, 5 N m (deg)": lambda knee: simulate(knee, "internal_rotation", 30.0).points[-1].reading,
    "external rotation 90 deg, 5 N m (deg)": lambda knee: simulate(knee, "external_rotation").points[-1].reading,
    "pivot shift 15 deg: lateral anterior (mm)": lambda knee: _pivot(knee, 15.0).lateral_anterior_translation_mm,
    "pivot shift 15 deg: internal (deg)": lambda knee: _pivot(knee, 15.0).internal_rotation_deg,
}


def _pivot(knee, flexion):
    result = pivot_shift(knee, [flexion])
    if result.gave_way:
        raise ConvergenceError(result.gave_way[0].why)
    return result.points[0]


def identified(folder: Path) -> tuple[dict[str, float], list]:
    """The generic measured knee's identified offsets (its strands' reference strains less the
    shape model's, one per group) and menisci, which every cohort knee takes."""
    generic = load_spec(MEASURED_MODEL)
    ssm = {s.name: s.reference_strain for s in load_measured_knee(folder, "mean").strands}
    offsets = {b.group: b.reference_strain - ssm[b.name] for b in generic.ligaments}
    return offsets, generic.contact.surfaces.menisci


def knee_model(folder: Path, name: str, offsets: dict[str, float], menisci: list):
    knee = load_measured_knee(folder, name)
    spec = measured_spec(knee, load_spec(DEFAULT_MODEL), mesh_files(folder, name), f"cohort knee {name}", menisci=menisci)
    return with_offsets(compile_model(spec), offsets)


def readings(model) -> dict[str, dict[str, float | None]]:
    out = {}
    for state, knee in (("intact", model), ("ACL-deficient", acl_deficient(model))):
        for figure, run in FIGURES.items():
            try:
                out.setdefault(figure, {})[state] = float(run(knee))
            except ConvergenceError:
                out.setdefault(figure, {})[state] = None  # gave way
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--knees", default=",".join(COHORT))
    parser.add_argument("--shape-model")
    args = parser.parse_args()
    folder = Path(args.shape_model) if args.shape_model else shape_model_folder()
    started = time.perf_counter()
    offsets, menisci = identified(folder)
    mean = readings(knee_model(folder, "mean", offsets, menisci))
    cohort = {name: readings(knee_model(folder, name, offsets, menisci)) for name in args.knees.split(",")}
    print(f"{len(cohort)} cohort knees in {time.perf_counter() - started:.0f} s (the mean knee's figure; the cohort's "
          "mean +- SD and range; how many gave way)")
    for figure in FIGURES:
        for state in ("intact", "ACL-deficient"):
            values = [r[figure][state] for r in cohort.values()]
            held = np.array([v for v in values if v is not None])
            gave = [name for name, v in zip(cohort, values, strict=True) if v is None]
            shown = (f"{held.mean():6.2f} +- {held.std(ddof=1) if len(held) > 1 else 0.0:5.2f} "
                     f"({held.min():.2f}-{held.max():.2f})" if len(held) else "      -")
            m = mean[figure][state]
            print(f"{figure:42s} {state:13s} mean knee {'gave way' if m is None else f'{m:6.2f}':>8s}  cohort {shown}"
                  + (f"  gave way: {len(gave)} ({', '.join(gave[:5])}{', ...' if len(gave) > 5 else ''})" if gave else ""))


if __name__ == "__main__":
    main()
