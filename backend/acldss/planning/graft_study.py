"""Dissertation Figure 3.4 on our knee: the Lachman curves of native-graft reconstructions
(one or two bundles) and of both bundles' resting length changed by -4 to +4 %.

Its statements (section 3.3.2): a single anterior bundle holds the knee to about 2.7 mm at
100 N; the posterior bundle adds little to the anterior restraint; the curve is very
sensitive to the resting length (as Bloemker et al. 2012 found).
"""

from __future__ import annotations

from pydantic import BaseModel

from ..knee.model import KneeModel, without
from ..protocols.lachman import DEFAULT_FORCES_N, lachman
from .candidates import NATIVE_ACL_STIFFNESS_N_PER_MM, Candidate, RestingLength
from .graft import reconstructed

RESTING_LENGTH_CHANGES_PCT = (-4.0, -2.0, 2.0, 4.0)
DISSERTATION = {"single_bundle_at_100n_mm": 2.7}


def _native(kind: str, change_pct: float) -> Candidate:
    return Candidate(id=f"{kind}{change_pct:+g}", bundles=kind, tibial_offset_mm=[0.0, 0.0],
                     femoral_offset_mm=[0.0, 0.0, 0.0], tension=RestingLength(resting_length_change_pct=change_pct),
                     graft="native", stiffness_n_per_mm=NATIVE_ACL_STIFFNESS_N_PER_MM)


class GraftStudy(BaseModel):
    flexion_deg: float
    force_n: list[float]
    curves: dict[str, list[float]]  # anterior translation (mm) at each force, by knee
    dissertation: dict[str, float]  # the figure's statements to compare with


def graft_study(injured: KneeModel, intact: KneeModel, flexion_deg: float = 25.0) -> GraftStudy:
    """Curves (anterior translation, mm, at the Lachman's load levels) by label: the intact knee, its
    anteromedial bundle alone (the posterior bundle cut), the single-bundle native graft
    (one bundle of the whole ACL's stiffness at the anteromedial attachments), the
    double-bundle native graft (the intact knee rebuilt), and that double graft with both
    resting lengths changed."""
    knees = {"intact": intact, "anteromedial bundle alone": without(intact, "pACL"),
             "single-bundle native graft": reconstructed(injured, intact, _native("single", 0.0)),
             "double-bundle native graft": reconstructed(injured, intact, _native("double", 0.0))}
    for change in RESTING_LENGTH_CHANGES_PCT:
        knees[f"double, resting length {change:+g} %"] = reconstructed(injured, intact, _native("double", change))
    curves = {label: lachman(knee, flexion_deg, list(DEFAULT_FORCES_N)).translations_mm() for label, knee in knees.items()}
    return GraftStudy(flexion_deg=flexion_deg, force_n=list(DEFAULT_FORCES_N), curves=curves, dissertation=DISSERTATION)
