"""What a protocol reports at one pose: coordinates in clinical units, every bundle's
strain and force, contact force, muscle forces."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel

from ..knee.forces import ExternalLoad, evaluate
from ..knee.kinematics import COORDINATES
from ..knee.model import KneeModel

CLINICAL_NAMES = {
    "anterior": "anterior_translation_mm",
    "superior": "superior_translation_mm",
    "lateral": "lateral_translation_mm",
    "flexion": "flexion_deg",
    "adduction": "adduction_deg",
    "internal_rotation": "internal_rotation_deg",
}


# A left knee is stored as the mirror image (z -> -z) of a right one: these coordinates
# turn sign under the mirror, and are reported with their clinical sense.
MIRRORED = ("lateral", "adduction", "internal_rotation")


def coordinates_clinical(q: np.ndarray, side: str = "right") -> dict[str, float]:
    out = {}
    for i, name in enumerate(COORDINATES):
        value = q[i] * 1e3 if i < 3 else np.degrees(q[i])
        out[CLINICAL_NAMES[name]] = float(-value if side == "left" and name in MIRRORED else value)
    return out


class LigamentState(BaseModel):
    strain: float
    force_n: float
    length_mm: float


class MuscleState(BaseModel):
    force_n: float


class KneeState(BaseModel):
    """One pose as every protocol reports it (coordinates keyed by CLINICAL_NAMES' values)."""

    coordinates: dict[str, float]
    ligaments: dict[str, LigamentState]
    muscles: dict[str, MuscleState]
    contact_force_n: float
    contact_center_of_pressure_mm: list[float] | None
    contact_peak_pressure_mpa: float


def knee_state(model: KneeModel, q: np.ndarray, load: ExternalLoad | None = None) -> dict:
    ev = evaluate(model, q, load=load)
    n = model.n_bundles
    contact = ev.contact
    pa = contact.pressure[0] * model.contact.areas
    total = float(pa.sum())
    cop = (pa @ model.contact.centroids / total * 1e3).tolist() if total > 0 else None
    return {
        "coordinates": coordinates_clinical(q, model.spec.side),
        "ligaments": {
            name: {"strain": float(ev.strains[0, i]), "force_n": float(ev.tensions[0, i]),
                   "length_mm": float(ev.lengths[0, i] * 1e3)}
            for i, name in enumerate(model.bundles.names)
        },
        "muscles": {name: {"force_n": float(ev.tensions[0, n + j])} for j, name in enumerate(model.muscles.names)},
        "contact_force_n": float(np.linalg.norm(contact.force[0])),
        "contact_center_of_pressure_mm": cop,
        "contact_peak_pressure_mpa": float(contact.pressure[0].max() / 1e6),
    }
