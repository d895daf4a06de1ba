"""A report's content: everything it states, as plain data, made from the calibration
summary and the plan result the API returns.  The PDF and the HTML render this; two
reports of the same inputs have the same content."""

from __future__ import annotations

import hashlib
import json
from importlib.metadata import version

from ..calibration.inputs import LachmanTest, MriLengths, Patient
from ..planning.table import KIND_LABEL

TOP = 5
LIMITS = ("This report is decision support computed from a generic knee model calibrated to the patient's "
          "Lachman test. It is not a validated clinical device: the model simplifies the knee (spherical condyles, "
          "no menisci, ligaments as lines, quasi-static activities), a single Lachman curve cannot identify every "
          "ligament parameter (see the starred ones), and its predictions have not been checked against "
          "this patient's outcome. The surgeon decides.")


def digest(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def report_content(code: str, patient: Patient, tests: list[LachmanTest], mri: MriLengths | None,
                   calibration: dict, plan: dict, report_date: str) -> dict:
    best = plan["candidates"][0]
    grid = [c for c in plan["candidates"] if c.get("kind", c["bundles"]) == best.get("kind", best["bundles"])
            and c["graft"] == best["graft"] and c.get("pretension_n") == best.get("pretension_n")]
    inputs = {"patient": patient.model_dump(mode="json", by_alias=True), "tests": [t.model_dump(mode="json") for t in tests],
              "mri": mri.model_dump(mode="json") if mri else None}
    return {
        "code": code, "date": report_date,
        "inputs": inputs,
        "calibration": {k: calibration[k] for k in ("rms_mm", "points", "parameters", "unidentifiable", "starts",
                                                    "near_optimal")},
        "reference": plan["reference"]["lachman"],
        "recommended": best["id"],
        "top": [{"rank": c["rank"], "id": c["id"], "strain_error": c["ranking_error"],
                 "difference_from_intact_mm": c["lachman"]["difference_from_intact_mm"],
                 "ikdc_grade": c["lachman"]["ikdc_grade"], "gait_peak_graft_strain":
                 c["activities"]["gait"]["peak_graft_strain"], "why": c["why"]} for c in plan["candidates"][:TOP]],
        "table_3_4": {"setting": f"{KIND_LABEL[best.get('kind', 'single' if best['bundles'] == 1 else 'double')]}, "
                                 f"{best['graft']}, "
                                 f"{best.get('pretension_n', best.get('resting_length_change_pct'))}",
                      "rows": [{"tibial_offset_mm": c["tibial_offset_mm"], "errors": c["strain_error"]} for c in grid]},
        "curves": {"flexion_deg": best["curves"]["flexion_deg"], "graft_AM": best["curves"]["strain"]["graft_AM"],
                   "intact_aACL": plan["reference"]["curves"]["strain"]["aACL"],
                   "lachman": {"candidate": best["curves"]["lachman"], "intact": plan["reference"]["curves"]["lachman"],
                               "acl_deficient": plan["acl_deficient"]["curves"]["lachman"]}},
        "lachman": best["lachman"], "activities": {a: {k: v for k, v in e.items() if k != "graft_strain"}
                                                   for a, e in best["activities"].items()},
        "knees": plan["knees"], "recommended_candidate": {k: best[k] for k in (
            "bundles", "tibial_offset_mm", "femoral_offset_mm", "graft", "stiffness_n_per_mm")} | {
            k: best[k] for k in ("pretension_n", "fixation_flexion_deg", "resting_length_change_pct", "kind",
                                 "kept_native") if k in best},
        "provenance": {"acldss_version": version("acldss"), "inputs_hash": digest(inputs),
                       "calibrated_model_hash": plan.get("models", {}).get("injured"),
                       "plan_hash": digest([c["id"] for c in plan["candidates"]] + [plan["options"]]),
                       "date": report_date},
        "limits": LIMITS,
    }
