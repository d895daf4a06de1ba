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


def knee_states(model: KneeModel, q: np.ndarray, load: ExternalLoad | None = None) -> list[dict]:
    """The states at poses ``q`` (B,6), evaluated in one batch (``load``'s magnitude may be
    one per pose): what ``KneeState`` and the protocols' points are made of."""
    ev = evaluate(model, q, load=load)
    n = model.n_bundles
    contact = ev.contact
    states = []
    for i in range(ev.q.shape[0]):
        pa = contact.pressure[i] * model.contact.areas
        total = float(pa.sum())
        states.append({
            "coordinates": coordinates_clinical(ev.q[i], model.spec.side),
            "ligaments": {name: {"strain": float(ev.strains[i, e]), "force_n": float(ev.tensions[i, e]),
                                 "length_mm": float(ev.lengths[i, e] * 1e3)}
                          for e, name in enumerate(model.bundles.names)},
            "muscles": {name: {"force_n": float(ev.tensions[i, n + j])} for j, name in enumerate(model.muscles.names)},
            "contact_force_n": float(np.linalg.norm(contact.force[i])),
            "contact_center_of_pressure_mm": (pa @ model.contact.centroids / total * 1e3).tolist() if total > 0 else None,
            "contact_peak_pressure_mpa": float(contact.pressure[i].max() / 1e6),
        })
    return states
