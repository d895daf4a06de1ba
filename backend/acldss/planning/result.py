"""A plan's result, typed: what the planner writes and the CLI, API, viewer, reports and
batch read.  Stored plans are JSON; ``PlanResult.model_validate`` reads them back."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, computed_field, model_validator

from .candidates import Candidate, Kind, Offset2, Offset3, PlanOptions, Pretension, RestingLength
from .naming import candidate_name


class LachmanCurve(BaseModel):
    flexion_deg: float
    force_n: list[float]
    anterior_translation_mm: list[float]
    # the pose at each force (clinical coordinate -> value per force), for the viewer's Lachman
    # slider; absent in plans stored before it
    coordinates: dict[str, list[float]] | None = None

    def at(self, force_n: float) -> float:
        """The translation at any force up to the test's top level (linear between levels)."""
        return float(np.interp(force_n, self.force_n, self.anterior_translation_mm))


class GaitBands(BaseModel):
    """A knee's bundle strains over the measured gait cycle: at each instant the least and
    greatest over every muscle coordination that holds the motion (``gait.simulate``)."""

    percent_cycle: list[float]
    toe_off_pct: float
    strain_min: dict[str, list[float]]
    strain_max: dict[str, list[float]]
    force_max_n: dict[str, list[float]]


class Curves(BaseModel):
    """A knee's passive flexion sweep (a value per angle, per bundle or coordinate), its
    Lachman test and, where the plan had a walking trial, its gait bands: what a candidate is
    judged by and the poses the viewer shows."""

    flexion_deg: list[float]
    strain: dict[str, list[float]]
    force_n: dict[str, list[float]]
    coordinates: dict[str, list[float]]
    lachman: LachmanCurve
    gait: GaitBands | None = None

    def along(self, values: list[float], flexion_deg) -> np.ndarray:
        """``values`` (one of this sweep's curves) at any flexion, linear between angles."""
        angles = np.asarray(self.flexion_deg)
        order = np.argsort(angles)
        return np.interp(flexion_deg, angles[order], np.asarray(values)[order])

    def strain_at(self, name: str, flexion_deg) -> np.ndarray:
        return self.along(self.strain[name], flexion_deg)


class LachmanAssessment(BaseModel):
    att_89_mm: float
    att_134_mm: float
    difference_from_intact_mm: float
    ikdc_grade: str


class ActivityStrains(BaseModel):
    """An activity's strains.  Schematic (``measured`` false: the passive sweep read at the
    activity's angles, one value per per cent) or measured (gait from the walking trial:
    every value the worst muscle coordination's, with the interval over all of them)."""

    peak_strain: dict[str, float]  # every ligament but the graft
    peak_graft_strain: float | None = None  # None for a knee without a graft
    slack_fraction: float | None = None  # of the cycle; measured: slack in every coordination
    graft_strain: list[float] | None = None  # per per cent of the cycle; measured: per instant, the greatest
    measured: bool = False
    percent_cycle: list[float] | None = None  # measured: the instants
    graft_strain_min: list[float] | None = None  # measured: per instant, the least
    peak_graft_strain_interval: list[float] | None = None  # the cycle's peak over coordinations: [least, greatest]
    peak_strain_interval: dict[str, list[float]] | None = None
    difference_from_intact: dict[str, list[float]] | None = None  # the peak interval's ends less the intact
    # knee's (the graft against the intact ACL's bundles)


class Assessment(BaseModel):
    strain_error: dict[str, float | None]  # per Table 3.4 column and "total"; None where the knee lacks it
    lachman: LachmanAssessment
    activities: dict[str, ActivityStrains]


class CandidateResult(Assessment):
    id: str
    kind: Kind
    bundles: int
    kept_native: list[str]
    tibial_offset_mm: Offset2
    # the tunnel on the plateau: % of its depth from the anterior edge, of its width from the
    # medial edge (planning.conventions); absent in plans stored before it
    tibial_position_pct: dict[str, float] | None = None
    femoral_offset_mm: Offset3
    graft: str
    stiffness_n_per_mm: float
    pretension_n: float | None = None
    fixation_flexion_deg: float | None = None
    resting_length_change_pct: float | None = None
    ranking_error: float
    rank: int
    pareto: bool
    why: str
    curves: Curves
    # with the plan's uncertainty only (planning.uncertainty)
    p_best: float | None = None  # the fraction of posterior samples in which it ranks first
    rank_interval: list[int] | None = None  # [5th, 95th] percentile of its rank
    laxity_interval_mm: list[float] | None = None  # the same of its 134 N difference from intact

    @model_validator(mode="before")
    @classmethod
    def _kind_of_older_plans(cls, data):
        """Plans stored before the candidate kinds name one by its bundle count."""
        if isinstance(data, dict) and "kind" not in data:
            data = {**data, "kind": "single" if data.get("bundles") == 1 else "double", "kept_native": []}
        return data

    @computed_field
    @property
    def name(self) -> str:
        """The candidate in a surgeon's words (``planning.naming``): what a person reads
        wherever the id would otherwise show; stored with the result."""
        return candidate_name(self)

    def candidate(self) -> Candidate:
        tension = (Pretension(pretension_n=self.pretension_n, fixation_flexion_deg=self.fixation_flexion_deg)
                   if self.pretension_n is not None else
                   RestingLength(resting_length_change_pct=self.resting_length_change_pct))
        return Candidate(id=self.id, bundles=self.kind, tibial_offset_mm=self.tibial_offset_mm,
                         femoral_offset_mm=self.femoral_offset_mm, tension=tension, graft=self.graft,
                         stiffness_n_per_mm=self.stiffness_n_per_mm)

    @property
    def tension_value(self) -> float:
        """The tension choice's one number: pretension (N) or resting-length change (%)."""
        return self.pretension_n if self.pretension_n is not None else self.resting_length_change_pct


class FailedCandidate(BaseModel):
    id: str
    error: str


class ReferenceLachman(BaseModel):
    att_89_mm: float
    att_134_mm: float


class Reference(BaseModel):
    lachman: ReferenceLachman
    curves: Curves


class DeficientResult(Assessment):
    curves: Curves


class Uncertainty(BaseModel):
    samples: int
    method: str
    clearly_best: bool  # the top candidate ranks first in at least half the samples
    summary: str  # one sentence a surgeon reads


class PlanResult(BaseModel):
    elapsed_s: float
    ranking_columns: list[str]  # the ligaments every candidate has: the ranking's sum
    reference: Reference  # the intact twin
    acl_deficient: DeficientResult
    options: PlanOptions
    candidates: list[CandidateResult]  # best first
    failed: list[FailedCandidate]
    knees: dict[str, str]  # "injured", "intact": model files (TOML), so a plan is enough to show it
    models: dict[str, str] | None = None  # content hashes, where the service stored the knees
    uncertainty: Uncertainty | None = None  # planned over posterior samples (planning.uncertainty)
    gait_note: str | None = None  # why the gait column is the schematic sweep, where it is

    def entry(self, candidate_id: str) -> CandidateResult:
        for e in self.candidates:
            if e.id == candidate_id:
                return e
        raise KeyError(f"candidate_id: no candidate {candidate_id!r} in this plan")
