"""A report's content: everything it states, as plain data, made from the calibration
summary and the plan result the API returns.  The PDF and the HTML render this; two
reports of the same inputs have the same content."""

from __future__ import annotations

import hashlib
import json
from importlib.metadata import version

from pydantic import BaseModel

from ..calibration import CalibrationSummary, FitSummary
from ..calibration.inputs import ExamTest, MriLengths, Patient
from ..planning.candidates import Candidate
from ..planning.result import ActivityStrains, LachmanAssessment, LachmanCurve, PlanResult, ReferenceLachman, Uncertainty
from ..planning.table import KIND_LABEL

TOP = 5
LIMITS = ("This report is decision support computed from a generic knee model calibrated to the patient's "
          "Lachman test. It is not a validated clinical device: the model simplifies the knee (spherical condyles, "
          "no menisci, ligaments as lines, quasi-static activities; gait from one healthy subject's walk scaled to "
          "the patient, the jump schematic), a single Lachman curve cannot identify every "
          "ligament parameter (see the starred ones), and its predictions have not been checked against "
          "this patient's outcome. The surgeon decides.")


def digest(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


class TopCandidate(BaseModel):
    rank: int
    id: str
    name: str = ""  # in a surgeon's words (planning.naming); empty in reports made before it
    strain_error: float
    difference_from_intact_mm: float
    ikdc_grade: str
    gait_peak_graft_strain: float
    gait_peak_graft_strain_interval: list[float] | None = None  # the measured walk's, over every coordination
    why: str
    tibial_position_pct: dict[str, float] | None = None  # absent in plans stored before it
    p_best: float | None = None  # planned under the calibration's uncertainty only
    rank_interval: list[int] | None = None


class GridRow(BaseModel):
    tibial_offset_mm: list[float]
    errors: dict[str, float | None]


class StrainErrorGrid(BaseModel):
    """Table 3.4 for the recommended candidate's setting: a row per tibial position."""

    setting: str
    rows: list[GridRow]


class ReportCurves(BaseModel):
    flexion_deg: list[float]
    graft_AM: list[float]  # noqa: N815 - the bundle's name
    intact_aACL: list[float]  # noqa: N815
    lachman: dict[str, LachmanCurve]  # candidate, intact, acl_deficient


class ReportProvenance(BaseModel):
    acldss_version: str
    inputs_hash: str
    calibrated_model_hash: str | None
    plan_hash: str
    date: str


class ReportContent(BaseModel):
    """Everything a report states; the PDF and the HTML render only this."""

    code: str
    date: str
    inputs: dict  # the patient, the tests and the MRI lengths as entered (JSON)
    calibration: FitSummary
    reference: ReferenceLachman
    recommended: str
    recommended_name: str = ""  # the recommended candidate in a surgeon's words (planning.naming)
    top: list[TopCandidate]
    table_3_4: StrainErrorGrid
    curves: ReportCurves
    lachman: LachmanAssessment
    activities: dict[str, ActivityStrains]  # without the per-cent graft strains
    knees: dict[str, str]
    recommended_candidate: Candidate
    kept_native: list[str]
    provenance: ReportProvenance
    limits: str
    uncertainty: Uncertainty | None = None


def report_content(code: str, patient: Patient, tests: list[ExamTest], mri: MriLengths | None,
                   calibration: CalibrationSummary, plan: PlanResult, report_date: str) -> ReportContent:
    best = plan.candidates[0]
    grid = [c for c in plan.candidates if (c.kind, c.graft, c.tension_value) == (best.kind, best.graft,
                                                                                   best.tension_value)]
    inputs = {"patient": patient.model_dump(mode="json", by_alias=True), "tests": [t.model_dump(mode="json") for t in tests],
              "mri": mri.model_dump(mode="json") if mri else None}
    reference = plan.reference
    return ReportContent(
        code=code, date=report_date, inputs=inputs, calibration=FitSummary(**dict(calibration)),
        reference=reference.lachman, recommended=best.id, recommended_name=best.name,
        top=[TopCandidate(rank=c.rank, id=c.id, name=c.name, strain_error=c.ranking_error, tibial_position_pct=c.tibial_position_pct,
                          difference_from_intact_mm=c.lachman.difference_from_intact_mm, ikdc_grade=c.lachman.ikdc_grade,
                          gait_peak_graft_strain=c.activities["gait"].peak_graft_strain,
                          gait_peak_graft_strain_interval=c.activities["gait"].peak_graft_strain_interval, why=c.why,
                          p_best=c.p_best, rank_interval=c.rank_interval)
             for c in plan.candidates[:TOP]],
        table_3_4=StrainErrorGrid(setting=f"{KIND_LABEL[best.kind]}, {best.graft}, {best.tension_value}",
                                  rows=[GridRow(tibial_offset_mm=c.tibial_offset_mm, errors=c.strain_error) for c in grid]),
        curves=ReportCurves(flexion_deg=best.curves.flexion_deg, graft_AM=best.curves.strain["graft_AM"],
                            intact_aACL=reference.curves.strain["aACL"],
                            lachman={"candidate": best.curves.lachman, "intact": reference.curves.lachman,
                                     "acl_deficient": plan.acl_deficient.curves.lachman}),
        lachman=best.lachman,
        activities={a: e.model_copy(update={"graft_strain": None}) for a, e in best.activities.items()},
        knees=plan.knees, recommended_candidate=best.candidate(), kept_native=best.kept_native,
        provenance=ReportProvenance(
            acldss_version=version("acldss"), inputs_hash=digest(inputs),
            calibrated_model_hash=(plan.models or {}).get("injured"),
            plan_hash=digest([c.id for c in plan.candidates] + [plan.options.model_dump(mode="json")]), date=report_date),
        limits=LIMITS, uncertainty=plan.uncertainty)
