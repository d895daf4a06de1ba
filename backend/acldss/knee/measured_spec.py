"""The model file of a measured knee: its surfaces and strands (``measured.MeasuredKnee``) in
place of a base knee's analytic condyles and averaged bundles; the base's tibial body,
joint, patella, muscles and landmarks kept (the frames are the same: the Lenhart 2015 knee's,
from which both come)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from .measured import MeasuredKnee
from .schema import Bundle, KneeSpec, MeasuredSurfaces, MeshFile, RimMeniscus

# each strand group's bundle in a surgeon's words (the names the planning and reports use)
SURGEON_BUNDLE = {"ACLam": "aACL", "ACLpl": "pACL", "PCLal": "aPCL", "PCLpm": "pPCL", "MCLs": "sMCL", "MCLd": "dMCL",
                  "MCLp": "POL", "LCL": "LCL", "PFL": "PFL", "pCAP": "pCAP", "ITB": "ITB"}
STRAND_SOURCE = ("Lenhart et al. 2015 (Ann Biomed Eng 43:2675) strand, at its node on the shape model of Clouthier "
                 "et al. 2019 (Med Eng Phys 66:47); stiffness from lenhart2015.osim; reference strain the shape "
                 "model's ReferenceStrain plus its group's offset identified from the cadaver corpus (bench/identify.py)")

# The shape model has no menisci: wedges of published shape on its plateaus' rims (menisci.py),
# widths and peripheral heights at the anterior horn, body and posterior horn from Dhananjaya et
# al. 2014 (MRI, 40 knees), extrusion from Bruns et al. 2014 (236 knees), the arcs' gaps chosen
# so that each covers as much of its plateau as Bloecker et al. 2011 measured (50 % medial, 58 %
# lateral; tests/engine/test_menisci.py); models/knee/reference/menisci. Their modulus is
# identified (protocols/identification.py): the value here is where the fit starts.
MENISCUS_SOURCE = ("Dhananjaya 2014 widths and heights, Bruns 2014 extrusion, gap for Bloecker 2011 coverage "
                   "(models/knee/reference/menisci); modulus identified from the cadaver corpus")
MENISCI = (
    RimMeniscus(compartment="medial", width_mm=[10.5, 7.8, 13.9], height_mm=[6.3, 5.2, 6.9], extrusion_mm=1.6,
                gap_deg=120.0, youngs_modulus_mpa=20.0, source=MENISCUS_SOURCE),
    RimMeniscus(compartment="lateral", width_mm=[11.8, 8.6, 12.0], height_mm=[4.8, 6.4, 7.0], extrusion_mm=0.6,
                gap_deg=100.0, youngs_modulus_mpa=20.0, source=MENISCUS_SOURCE),
)


def mesh_file(path: Path, relative_to: Path | None) -> MeshFile:
    """A model file's reference to the mesh at ``path`` (relative to ``relative_to`` where given)."""
    shown = path.relative_to(relative_to) if relative_to is not None else path
    return MeshFile(path=str(shown), sha256=hashlib.sha256(path.read_bytes()).hexdigest())


def measured_spec(knee: MeasuredKnee, base: KneeSpec, meshes: dict[str, Path], name: str,
                  relative_to: Path | None = None, menisci=MENISCI) -> KneeSpec:
    """``base`` with ``knee``'s surfaces (``meshes``: the four files the knee was read from,
    in the shape model's MRI axes), strands and ``menisci``."""
    ligaments = [Bundle(name=s.name, group=SURGEON_BUNDLE[s.group], femur_mm=list(s.femur_mm), tibia_mm=list(s.tibia_mm),
                        stiffness_n=s.linear_stiffness_n, reference_strain=s.reference_strain, source=STRAND_SOURCE)
                 for s in knee.strands]
    surfaces = MeasuredSurfaces(**{part: mesh_file(path, relative_to) for part, path in meshes.items()}, axes="mri",
                                menisci=list(menisci), source=knee.source)
    contact = base.contact.model_copy(update={"compartments": [], "surfaces": surfaces})
    return KneeSpec.model_validate({**base.model_dump(), "name": name, "ligaments": [b.model_dump() for b in ligaments],
                                    "contact": contact.model_dump(), "provenance": None})
