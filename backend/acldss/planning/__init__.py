"""Surgical planning (dissertation section 3.3.2): every candidate graft simulated on the
patient's knee and compared with the intact twin.

Per candidate: passive flexion from 90 deg to extension (1 deg; the criterion reads
0-80 deg, the activities up to 90 deg), the Lachman test at the patient's test flexion,
and the activity strains.  Ranked by total strain error over the ligaments every
candidate has (a single-bundle graft has no posterolateral bundle, so the pACL column
then leaves the ranking), with the laxity and activity criteria alongside and the Pareto
set over (strain error, |laxity difference|, peak graft strain in gait).
"""

from __future__ import annotations

import math
import time

from ..knee.equilibrium import ConvergenceError
from ..knee.model import KneeModel, acl_deficient
from ..knee.schema import dumps_spec
from ..parallel import run_all
from ..protocols.flexion import passive_flexion
from ..protocols.lachman import lachman
from .activities import MAX_FLEXION_DEG
from .cache import ResultCache
from .candidates import Candidate, PlanOptions, Pretension
from .graft import GRAFT_NAMES, KEPT_NATIVE, reconstructed
from .score import activity_strains, ikdc_grade, pareto, strain_error, why

SWEEP_START_DEG = 5.0 * math.ceil(MAX_FLEXION_DEG / 5.0)
LACHMAN_LEVELS_N = (0.0, 30.0, 67.0, 89.0, 100.0, 134.0)


def simulate(knee: KneeModel, lachman_flexion_deg: float) -> dict:
    """The curves a candidate is judged by, and the poses the viewer shows."""
    sweep = passive_flexion(knee, SWEEP_START_DEG, 0.0, 1.0)["points"]
    test = lachman(knee, lachman_flexion_deg, list(LACHMAN_LEVELS_N))["points"]
    return {
        "flexion_deg": [p["flexion_deg"] for p in sweep],
        "strain": {name: [p["ligaments"][name]["strain"] for p in sweep] for name in knee.bundles.names},
        "force_n": {name: [p["ligaments"][name]["force_n"] for p in sweep] for name in knee.bundles.names},
        "coordinates": {key: [p["coordinates"][key] for p in sweep] for key in sweep[0]["coordinates"]},
        "lachman": {"flexion_deg": lachman_flexion_deg, "force_n": list(LACHMAN_LEVELS_N),
                    "anterior_translation_mm": [p["anterior_translation_mm"] for p in test]},
    }


def _at(curves: dict, force: float) -> float:
    return curves["lachman"]["anterior_translation_mm"][LACHMAN_LEVELS_N.index(force)]


def _simulate_candidate(task) -> dict:
    injured, intact, candidate, flexion, cache_dir = task
    cache = ResultCache(cache_dir) if cache_dir else None
    key = candidate.key(injured.content_hash, intact.content_hash, str(flexion))
    if cache is not None and (hit := cache.get(key)) is not None:
        return hit
    try:
        curves = simulate(reconstructed(injured, intact, candidate), flexion)
    except ConvergenceError as err:
        return {"error": f"did not converge: {err}"}  # said, not cached, never scored
    except Exception as err:  # noqa: BLE001 - one candidate never ends the plan; the reason is kept
        return {"error": f"could not be simulated ({type(err).__name__}: {err})"}
    if cache is not None:
        cache.put(key, curves)
    return curves


def _assess(curves: dict, reference: dict, graft_names: list[str], missing_as_zero: bool = False) -> dict:
    errors = strain_error(curves, reference, missing_as_zero)
    att_134, reference_134 = _at(curves, 134.0), _at(reference, 134.0)
    return {"strain_error": errors,
            "lachman": {"att_89_mm": _at(curves, 89.0), "att_134_mm": att_134,
                        "difference_from_intact_mm": att_134 - reference_134,
                        "ikdc_grade": ikdc_grade(att_134 - reference_134)},
            "activities": activity_strains(curves, graft_names)}


def _entry(candidate: Candidate, curves: dict, reference: dict) -> dict:
    tension = candidate.tension
    entry = {"id": candidate.id, "kind": candidate.bundles, "bundles": len(GRAFT_NAMES[candidate.bundles]),
             "kept_native": list(KEPT_NATIVE[candidate.bundles]),
             "tibial_offset_mm": candidate.tibial_offset_mm, "femoral_offset_mm": candidate.femoral_offset_mm,
             "graft": candidate.graft, "stiffness_n_per_mm": candidate.stiffness_n_per_mm}
    if isinstance(tension, Pretension):
        entry.update(pretension_n=tension.pretension_n, fixation_flexion_deg=tension.fixation_flexion_deg)
    else:
        entry["resting_length_change_pct"] = tension.resting_length_change_pct
    entry.update(_assess(curves, reference, list(GRAFT_NAMES[candidate.bundles])))
    entry["curves"] = curves
    return entry


def plan(injured: KneeModel, intact: KneeModel, options: PlanOptions | None = None, workers: int | None = None,
         progress=None, cancel=None, cache: ResultCache | None = None) -> dict:
    """Every candidate of ``options`` on ``injured`` (the patient's ACL-deficient knee),
    judged against ``intact`` (its twin with a native ACL)."""
    started = time.perf_counter()
    options = options or PlanOptions()
    flexion = options.lachman_flexion_deg
    candidates = options.candidates()
    cache_dir = str(cache.directory) if cache is not None else None
    reference, deficient = (simulate(intact, flexion), simulate(injured, flexion))
    tasks = [(injured, intact, c, flexion, cache_dir) for c in candidates]
    results = run_all(_simulate_candidate, tasks, workers, progress, cancel, what="candidates")
    failed = [{"id": c.id, "error": r["error"]} for c, r in zip(candidates, results, strict=True) if "error" in r]
    entries = [_entry(c, r, reference) for c, r in zip(candidates, results, strict=True) if "error" not in r]
    if not entries:
        raise ConvergenceError("no candidate could be simulated: " + "; ".join(f["error"] for f in failed[:3]))
    common = [name for name in reference["strain"]
              if all(e["strain_error"][name] is not None for e in entries)]
    for e in entries:
        e["strain_error"]["total"] = sum(v for v in e["strain_error"].values() if v is not None)
        e["ranking_error"] = sum(e["strain_error"][name] for name in common)
    entries.sort(key=lambda e: e["ranking_error"])
    front = pareto([(e["ranking_error"], abs(e["lachman"]["difference_from_intact_mm"]),
                     e["activities"]["gait"]["peak_graft_strain"]) for e in entries])
    for rank, (e, on_front) in enumerate(zip(entries, front, strict=True), start=1):
        e["rank"], e["pareto"] = rank, on_front
    for e in entries:
        e["why"] = why(e, entries[0]["ranking_error"], _at(reference, 134.0), common)
    injured_entry = _assess(deficient, reference, [], missing_as_zero=True)
    injured_entry["strain_error"]["total"] = sum(v for v in injured_entry["strain_error"].values() if v is not None)
    return {"elapsed_s": time.perf_counter() - started, "ranking_columns": common,
            "reference": {"lachman": {"att_89_mm": _at(reference, 89.0), "att_134_mm": _at(reference, 134.0)},
                          "curves": reference},
            "acl_deficient": {**injured_entry, "curves": deficient},
            "options": options.model_dump(mode="json"), "candidates": entries, "failed": failed,
            # the knees themselves, so that a plan file is enough to show it (the viewer)
            "knees": {"injured": dumps_spec(injured.spec), "intact": dumps_spec(intact.spec)}}


def knees_for(model: KneeModel, twin: KneeModel | None = None) -> tuple[KneeModel, KneeModel]:
    """(injured, intact) from a model file's knee: a knee with an ACL is the intact
    reference and its ACL-deficient variant the injured knee; a calibrated knee without
    one needs its intact twin."""
    if {"aACL", "pACL"} <= set(model.bundles.names):
        return acl_deficient(model), model
    if twin is None:
        raise ValueError("model: a knee without an ACL needs its intact twin (calibrate writes it beside the "
                         "calibrated knee as <name>-intact-twin.toml)")
    return model, twin
