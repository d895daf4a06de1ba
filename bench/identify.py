"""The measured knee's free parameters identified from the cadaver corpus, with the fitted
and the held-out rows' errors printed apart (protocols/identification.py says what is free,
how it is weighted and what is held out).

    python bench/identify.py [--shape-model FOLDER] [--evaluations 30] [--prior-sd 0.1] [--menisci]
                             [--write models/knee/measured.toml]

The knee is built afresh from the shape model (its own reference strains), so the offsets
printed are from the shape model's strains, and ``--write`` writes that knee with them as the
model file. ``--menisci`` gives it the published menisci and fits their modulus too: on this
knee the ACL-deficient drawer near extension then meets a fold at nearly every load step (the
femur riding over the posterior horn), and one row's prediction takes minutes, so they are
left out by default until the continuation handles it.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from dataclasses import replace

import numpy as np
from acldss.knee.measured import load_measured_knee, mesh_files, shape_model_folder
from acldss.knee.measured_contact import MODELS_DIR
from acldss.knee.measured_spec import MENISCI, measured_spec
from acldss.knee.model import compile_model
from acldss.knee.schema import DEFAULT_MODEL, load_spec, write_spec
from acldss.protocols.corpus import load_corpus
from acldss.protocols.identification import MENISCUS, PRIOR_SD, held_out, identify, knee_parameters, simulable

HEADER = """acldss measured adult right knee: the shape model's mean knee (Clouthier et al. 2019, built on the
Lenhart 2015 knee's MRI geometry; GPL-3.0, NOTICE): its real bone and cartilage surfaces
(meshes/ssm-mean/, MRI axes), all 56 of the Lenhart knee's tibiofemoral ligament strands at
their nodes on those meshes (ACL am and pl, PCL al and pm, superficial, deep and posteromedial MCL,
LCL, popliteofibular ligament, posterior capsule, iliotibial band), each in its surgeon's bundle
(group). Contact: the femoral cartilage's distance field against the tibial cartilage's faces
(knee/field_contact.py). Each group's reference strains are the shape model's plus one offset,
identified from the cadaver corpus (models/knee/reference) with part of it held out: written by
`python bench/identify.py --write`, which prints the fitted and held-out errors. No menisci yet
(`--menisci` adds the published ones and fits their modulus; see that bench's docstring).
The tibial body, joint, patella, muscles and landmarks are the anatomic knee's (the same frames:
femur_distal_r and tibia_proximal_r of lenhart2015.osim).
Frames: femur (fixed, ground) and tibia frames coincide at the reference pose (all six
coordinates zero). Axes x anterior, y superior, z lateral. Units are in the key names."""


def fresh_knee(folder, menisci: bool):
    """The mean knee from the shape model, as the model file is written (meshes beside it)."""
    meshes = {part: MODELS_DIR / "meshes" / "ssm-mean" / path.name for part, path in mesh_files(folder, "mean").items()}
    spec = measured_spec(load_measured_knee(folder, "mean"), load_spec(DEFAULT_MODEL), meshes,
                         "measured adult right knee (shape-model mean)", relative_to=MODELS_DIR,
                         menisci=MENISCI if menisci else ())
    return compile_model(spec)


def _shown(value, unit):
    return "gave way" if value is None else f"{value:7.2f} {unit}"


def report(label, results):
    print(f"\n{label} ({len(results)} rows)")
    print(f"  {'source':26s} {'protocol':18s} {'state':14s} {'flex':>4s} {'measure':22s} {'published':>17s} "
          f"{'model':>10s} {'z':>6s}")
    z = []
    for r in results:
        sd = f"{r.sd:.1f}{'*' if r.sd_assumed else ''}"
        score = None if r.model is None else r.error / r.sd
        z.append(np.inf if score is None else score)
        print(f"  {r.row.file:26s} {r.row.protocol:18s} {r.row.state:14s} {r.row.flexion_deg:4.0f} {r.row.measure:22s} "
              f"{r.row.mean:8.1f} +- {sd:5s} {_shown(r.model, r.row.unit):>10s} "
              f"{'' if score is None else f'{score:6.2f}'}")
    for unit in sorted({r.row.unit for r in results}):
        errors = [r.error for r in results if r.row.unit == unit and r.model is not None]
        gave = sum(r.model is None for r in results if r.row.unit == unit)
        rms = float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan")
        print(f"  RMS error in {unit}: {rms:.2f} over {len(errors)} rows" + (f", {gave} gave way" if gave else ""))
    finite = np.array([v for v in z if np.isfinite(v)])
    print(f"  RMS of (model - mean) / SD: {np.sqrt(np.mean(finite ** 2)):.2f}" + ("  (* SD assumed)" if any(
        r.sd_assumed for r in results) else ""))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape-model")
    parser.add_argument("--evaluations", type=int, default=30)
    parser.add_argument("--prior-sd", type=float, default=PRIOR_SD, help="the group offsets' prior SD (strain)")
    parser.add_argument("--menisci", action="store_true")
    parser.add_argument("--write")
    args = parser.parse_args()
    folder = args.shape_model or shape_model_folder()
    knee = fresh_knee(folder, args.menisci)
    corpus = load_corpus()
    reasons = Counter(why for row in corpus if (why := simulable(row)))
    rows = [row for row in corpus if simulable(row) is None]
    fitted, kept = [r for r in rows if not held_out(r)], [r for r in rows if held_out(r)]
    parameters = [replace(p, prior_sd=args.prior_sd) if not p.meniscal else p for p in knee_parameters(knee)]
    print(f"corpus: {len(corpus)} rows; {len(rows)} simulable, {len(fitted)} fitted, {len(kept)} held out")
    for why, count in reasons.most_common():
        print(f"  not simulable ({count}): {why}")
    started = time.perf_counter()
    result = identify(knee, fitted, kept, parameters, max_evaluations=args.evaluations,
                      log=lambda line: print(f"  [{time.perf_counter() - started:5.0f} s] {line}", flush=True))
    print(f"\nfitted {len(parameters)} parameters in {time.perf_counter() - started:.0f} s "
          f"({result.cost_evaluations} evaluations)")
    for name, value in result.values.items():
        shown = (f"x {np.exp(value):.3g} (E = {result.knee.spec.contact.surfaces.menisci[0].youngs_modulus_mpa:.3g} MPa)"
                 if name == MENISCUS else f"{value:+.4f} strain")
        print(f"  {name:18s} {shown}")
    report("fitted", result.fitted)
    report("held out", result.held_out)
    if args.write:
        write_spec(result.knee.spec, args.write, comment=HEADER)
        print(f"\nwrote {args.write}")


if __name__ == "__main__":
    main()
