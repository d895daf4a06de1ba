"""Dissertation Figure 3.4 on our knee: the Lachman curves of native-graft reconstructions
(one or two bundles) and of both bundles' resting length changed by -4 to +4 %.

Its statements (section 3.3.2): a single anterior bundle holds the knee to about 2.7 mm at
100 N; the posterior bundle adds little to the anterior restraint; the curve is very
sensitive to the resting length (as Bloemker et al. 2012 found).
"""

from __future__ import annotations

from ..knee.model import KneeModel, without
from ..protocols.lachman import lachman
from .candidates import Candidate, RestingLength
from .graft import reconstructed

FORCES_N = (0.0, 30.0, 67.0, 89.0, 100.0, 134.0)
RESTING_LENGTH_CHANGES_PCT = (-4.0, -2.0, 2.0, 4.0)
DISSERTATION = {"single_bundle_at_100n_mm": 2.7}


def _native(kind: str, change_pct: float) -> Candidate:
    return Candidate(id=f"{kind}{change_pct:+g}", bundles=kind, tibial_offset_mm=[0.0, 0.0],
                     femoral_offset_mm=[0.0, 0.0, 0.0], tension=RestingLength(resting_length_change_pct=change_pct),
                     graft="native", stiffness_n_per_mm=240.0)


def graft_study(injured: KneeModel, intact: KneeModel, flexion_deg: float = 25.0) -> dict:
    """Curves (anterior translation, mm, at FORCES_N) by label: the intact knee, its
    anteromedial bundle alone (the posterior bundle cut), the single-bundle native graft
    (one bundle of the whole ACL's stiffness at the anteromedial attachments), the
    double-bundle native graft (the intact knee rebuilt), and that double graft with both
    resting lengths changed."""
    knees = {"intact": intact, "anteromedial bundle alone": without(intact, "pACL"),
             "single-bundle native graft": reconstructed(injured, intact, _native("single", 0.0)),
             "double-bundle native graft": reconstructed(injured, intact, _native("double", 0.0))}
    for change in RESTING_LENGTH_CHANGES_PCT:
        knees[f"double, resting length {change:+g} %"] = reconstructed(injured, intact, _native("double", change))
    curves = {label: [p["anterior_translation_mm"] for p in lachman(knee, flexion_deg, list(FORCES_N))["points"]]
              for label, knee in knees.items()}
    return {"flexion_deg": flexion_deg, "force_n": list(FORCES_N), "curves": curves, "dissertation": DISSERTATION}
