"""The compiled knee: immutable SI arrays made once from a model file.

Variants (an ACL-deficient knee, changed bundle parameters, an added graft) are new
models made by pure functions from another; nothing here is edited in place, so a model
can be shared by parallel sweeps.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import ligaments as lig
from .contact import ContactSurface
from .foundation import foundation_modulus
from .geometry import meniscus_mesh, rimmed_plateau
from .kinematics import COORDINATES
from .measured_contact import measured_contact
from .paths import PatellaTrack, PathSet, Wrap
from .schema import DEFAULT_MODEL, ROTATIONS, Bundle, KneeSpec, WrapCylinder, load_spec

MM = 1e-3
DEG = np.pi / 180.0


@dataclass(frozen=True)
class Bundles:
    names: tuple[str, ...]
    stiffness: np.ndarray  # N per unit strain
    zero_load_length: np.ndarray  # m
    reference_length: np.ndarray  # m
    damping: np.ndarray  # N s


@dataclass(frozen=True)
class Muscles:
    names: tuple[str, ...]
    fmax: np.ndarray
    optimal_length: np.ndarray
    slack_length: np.ndarray
    pennation: np.ndarray
    activation: np.ndarray


@dataclass(frozen=True)
class KneeModel:
    spec: KneeSpec
    bundles: Bundles
    muscles: Muscles
    paths: PathSet  # bundles first, then muscles
    contact: ContactSurface
    tibia_mass: float
    tibia_com: np.ndarray
    tibia_inertia: np.ndarray  # (3,3) about the com
    gravity: np.ndarray
    damping: np.ndarray  # (6,) per coordinate, pinocchio order
    lower: np.ndarray
    upper: np.ndarray
    load_point: np.ndarray
    arthrometer_point: np.ndarray
    # an unloaded equilibrium that the knee's continuations start from (a grafted knee's
    # fixation pose: the path it follows passes there, which one rebuilt from extension
    # with the graft already tight need not find)
    rest_pose: np.ndarray | None = None

    @property
    def n_bundles(self) -> int:
        return len(self.bundles.names)

    @property
    def reference_strain(self) -> np.ndarray:
        return np.array([b.reference_strain for b in self.spec.ligaments])

    @cached_property
    def content_hash(self) -> str:
        """Hash of the model's defining data (its spec without the provenance, which records
        when it was made, not what it is), for caching and provenance."""
        text = json.dumps(self.spec.model_dump(mode="json", exclude={"provenance"}), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _path_points(bundle: Bundle) -> list[tuple[str, np.ndarray | None]]:
    via = [(p.body, np.array(p.point_mm) * MM) for p in bundle.via]
    return [("femur", np.array(bundle.femur_mm) * MM), *via, ("tibia", np.array(bundle.tibia_mm) * MM)]


def _coordinate_arrays(spec: KneeSpec):
    by_name = {c.name: c for c in spec.joint.coordinates}
    lower, upper, damping = np.empty(6), np.empty(6), np.empty(6)
    for i, name in enumerate(COORDINATES):
        c = by_name[name]
        scale = DEG if name in ROTATIONS else MM
        lower[i], upper[i] = c.range[0] * scale, c.range[1] * scale
        damping[i] = c.damping
    return lower, upper, damping


class ContactBody(NamedTuple):
    """One contact body of a condyle (femur frame, mm): a sphere, or a torus of tube radius
    ``radius_mm`` about a circle of ``major_mm`` round z, meeting the faces on the
    ``gate_normal`` side of the plane through ``gate_mm`` (a zero normal: every face)."""

    center_mm: tuple
    radius_mm: float
    major_mm: float = 0.0
    gate_mm: tuple = (0.0, 0.0, 0.0)
    gate_normal: tuple = (0.0, 0.0, 0.0)


def gate_normal(condyle_center, facet_center) -> np.ndarray:
    """The unit normal of the gate between a condyle's arcs, towards the facet's side: in the
    sagittal plane, perpendicular to the line through both centres, pointing anteriorly."""
    u = np.subtract(condyle_center, facet_center)[:2]
    front = np.array([-u[1], u[0], 0.0])
    return front * (np.sign(front[0]) or 1.0) / np.linalg.norm(front)


def two_arcs(comp) -> tuple[ContactBody, ContactBody]:
    """A two-arc condyle's bodies: the sphere behind the line through both centres, the
    extension facet's torus in front of it (the side towards anterior)."""
    facet, center = comp.extension_facet, np.array(comp.condyle_center_mm)
    front = gate_normal(center, facet.center_mm)
    sphere = ContactBody(tuple(center), comp.condyle_radius_mm, 0.0, tuple(center), tuple(-front))
    torus = ContactBody(tuple(facet.center_mm), comp.condyle_radius_mm, facet.radius_mm - comp.condyle_radius_mm,
                  tuple(center), tuple(front))
    return sphere, torus


def _contact(spec: KneeSpec) -> ContactSurface:
    """The plateaus' faces (with their slabs' rim walls) and each meniscal horn's, every
    face with its foundation; a measured knee's from its meshes (``measured_contact``)."""
    c = spec.contact
    if c.surfaces is not None:
        return measured_contact(c)
    cartilage = foundation_modulus(c.youngs_modulus_mpa * 1e6, c.poisson_ratio)
    meshes, compartment, modulus, thickness, meniscal = [], [], [], [], []
    bodies = [ContactBody(comp.condyle_center_mm, comp.condyle_radius_mm) for comp in c.compartments]
    for k, comp in enumerate(c.compartments):
        layers = [(rimmed_plateau(comp), cartilage, c.thickness_mm, False)]
        if comp.meniscus is not None:
            m = comp.meniscus
            layers.append((meniscus_mesh(comp), foundation_modulus(m.youngs_modulus_mpa * 1e6, c.poisson_ratio),
                           m.thickness_mm, True))
        # each of the condyle's arcs meets the compartment's faces on its side of the gate:
        # an extension facet is a further body with its own copy of them
        facets = [k]
        if comp.extension_facet is not None:
            bodies[k], facet = two_arcs(comp)
            facets.append(len(bodies))
            bodies.append(facet)
        for body in facets:
            for mesh, k_face, h_mm, horn in layers:
                meshes.append(mesh)
                compartment.append(np.full(len(mesh.faces), body))
                modulus.append(np.full(len(mesh.faces), k_face))
                thickness.append(np.full(len(mesh.faces), h_mm * MM))
                meniscal.append(np.full(len(mesh.faces), horn))
    return ContactSurface(
        centroids=np.concatenate([m.triangles_center for m in meshes]),
        areas=np.concatenate([m.area_faces for m in meshes]),
        compartment=np.concatenate(compartment),
        sphere_centers=np.array([b.center_mm for b in bodies]) * MM,
        sphere_radii=np.array([b.radius_mm for b in bodies]) * MM,
        major_radii=np.array([b.major_mm for b in bodies]) * MM,
        gate_points=np.array([b.gate_mm for b in bodies]) * MM,
        gate_normals=np.array([b.gate_normal for b in bodies], dtype=float),
        modulus=cartilage,
        thickness=c.thickness_mm * MM,
        nonlinear=c.law == "nonlinear",
        dissipation=c.dissipation_s_per_m,
        face_modulus=np.concatenate(modulus),
        face_thickness=np.concatenate(thickness),
        meniscal=np.concatenate(meniscal),
    )


def _patella(spec: KneeSpec) -> PatellaTrack:
    p = spec.patella
    return PatellaTrack(np.array(p.center_mm) * MM, p.radius_mm * MM, p.angle_at_extension_deg * DEG,
                        p.rotation_per_flexion)


def _wrap(cylinder: WrapCylinder | None) -> Wrap | None:
    if cylinder is None:
        return None
    sense = 1.0 if cylinder.side == "posterior" else -1.0
    return Wrap(np.array(cylinder.center_mm) * MM, cylinder.radius_mm * MM, sense)


def _tension_elements(spec: KneeSpec, patella: PatellaTrack) -> tuple[Bundles, Muscles, PathSet]:
    paths = [_path_points(b) for b in spec.ligaments]
    paths += [[(p.body, None if p.point_mm is None else np.array(p.point_mm) * MM) for p in m.path]
              for m in spec.muscles]
    wraps = [None] * len(spec.ligaments) + [_wrap(m.wrap) for m in spec.muscles]
    pathset = PathSet.build(paths, patella, wraps)
    n = len(spec.ligaments)
    zero = np.zeros((1, 6))
    geometric = pathset.lengths(zero)[0, :n]
    given = np.array([b.reference_length_mm * MM if b.reference_length_mm else np.nan for b in spec.ligaments])
    reference = np.where(np.isnan(given), geometric, given) if n else geometric
    strain = np.array([b.reference_strain for b in spec.ligaments])
    bundles = Bundles(
        names=tuple(b.name for b in spec.ligaments),
        stiffness=np.array([b.stiffness_n for b in spec.ligaments]),
        zero_load_length=lig.zero_load_length(reference, strain),
        reference_length=reference,
        damping=np.array([b.damping_n_s for b in spec.ligaments]),
    )
    ms = spec.muscles
    muscles = Muscles(
        names=tuple(m.name for m in ms),
        fmax=np.array([m.max_isometric_force_n for m in ms]),
        optimal_length=np.array([m.optimal_fiber_length_mm for m in ms]) * MM,
        slack_length=np.array([m.tendon_slack_length_mm for m in ms]) * MM,
        pennation=np.array([m.pennation_deg for m in ms]) * DEG,
        activation=np.array([m.activation for m in ms]),
    )
    return bundles, muscles, pathset


def compile_model(spec: KneeSpec, contact: ContactSurface | None = None) -> KneeModel:
    """The model of a spec; ``contact``, if given, is the spec's surface already built."""
    patella = _patella(spec)
    bundles, muscles, pathset = _tension_elements(spec, patella)
    lower, upper, damping = _coordinate_arrays(spec)
    ixx, iyy, izz, ixy, ixz, iyz = spec.tibia.inertia_kg_m2
    return KneeModel(
        spec=spec,
        bundles=bundles,
        muscles=muscles,
        paths=pathset,
        contact=contact or _contact(spec),
        tibia_mass=spec.tibia.mass_kg,
        tibia_com=np.array(spec.tibia.com_mm) * MM,
        tibia_inertia=np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]),
        gravity=np.array(spec.gravity.vector_m_per_s2),
        damping=damping,
        lower=lower,
        upper=upper,
        load_point=np.array(spec.landmarks.lachman_load_mm) * MM,
        arthrometer_point=np.array(spec.landmarks.arthrometer_mm) * MM,
    )


def load_model(path: str | Path | None = None) -> KneeModel:
    return compile_model(load_spec(path or DEFAULT_MODEL))


def with_spec(model: KneeModel, spec: KneeSpec) -> KneeModel:
    """A model with a changed spec, re-using the contact surface when it is unchanged."""
    return compile_model(spec, model.contact if spec.contact == model.spec.contact else None)


def bundle_indices(model: KneeModel, *names: str) -> list[int]:
    """The indices of the bundles named, or of every strand of a named group (a measured
    knee's aACL is its ACLam1..6)."""
    return [i for i, b in enumerate(model.spec.ligaments) if b.name in names or b.group in names]


def without(model: KneeModel, *names: str) -> KneeModel:
    """The model with the named bundles removed (``without(m, "aACL", "pACL")``: ACL-deficient);
    a name may be a group's, which removes every strand of it (a measured knee's ACLam1..6)."""
    unknown = set(names) - set(model.bundles.names) - {b.group for b in model.spec.ligaments}
    if unknown:
        raise KeyError(f"no bundles named {sorted(unknown)}")
    kept = [b for b in model.spec.ligaments if b.name not in names and b.group not in names]
    return with_spec(model, model.spec.model_copy(update={"ligaments": kept}))


def acl_deficient(model: KneeModel) -> KneeModel:
    return without(model, "aACL", "pACL")


def with_bundles(model: KneeModel, *bundles: Bundle) -> KneeModel:
    """The model with bundles added, or replaced where a name already exists (a graft)."""
    new = {b.name: b for b in bundles}
    kept = [new.pop(b.name, b) for b in model.spec.ligaments]
    spec = model.spec.model_copy(update={"ligaments": kept + list(new.values())})
    return with_spec(model, KneeSpec.model_validate(spec.model_dump()))


def with_bundle_changes(model: KneeModel, name: str, **changes) -> KneeModel:
    """The model with one bundle's fields changed (e.g. ``stiffness_n=2000``)."""
    current = {b.name: b for b in model.spec.ligaments}
    if name not in current:
        raise KeyError(f"no bundle named {name!r}")
    updated = Bundle.model_validate({**current[name].model_dump(), **changes})
    return with_bundles(model, updated)


def with_bundle_parameters(model: KneeModel, names, stiffness_n, reference_strain) -> KneeModel:
    """The model with the named bundles' stiffness and reference strain set: the fast
    variant for a fit's inner loop (no recompilation; the spec is kept consistent)."""
    index = [model.bundles.names.index(n) for n in names]
    k, strain = model.bundles.stiffness.copy(), model.reference_strain.copy()
    k[index], strain[index] = stiffness_n, reference_strain
    changed = dict(zip(names, zip(stiffness_n, reference_strain, strict=True), strict=True))
    ligaments = [b.model_copy(update={"stiffness_n": float(changed[b.name][0]),
                                      "reference_strain": float(changed[b.name][1])}) if b.name in changed else b
                 for b in model.spec.ligaments]
    bundles = replace(model.bundles, stiffness=k,
                      zero_load_length=lig.zero_load_length(model.bundles.reference_length, strain))
    return replace(model, spec=model.spec.model_copy(update={"ligaments": ligaments}), bundles=bundles)


def meniscus_modulus_mpa(model: KneeModel) -> float | None:
    """The Young's modulus of the knee's meniscal horns (one for all: a calibration fits it
    as one parameter), or None where the knee has none."""
    moduli = {m.youngs_modulus_mpa for m in _menisci(model.spec.contact)}
    if len(moduli) > 1:
        raise ValueError("the meniscal horns have different moduli: a fit sets them as one")
    return moduli.pop() if moduli else None


def with_meniscus_modulus(model: KneeModel, youngs_modulus_mpa: float) -> KneeModel:
    """The model with every meniscal horn's Young's modulus set: the fast variant for a
    fit's inner loop (the contact surface's horn faces rescaled, no remeshing; the spec is
    kept consistent)."""
    contact = model.spec.contact
    modulus = {"youngs_modulus_mpa": float(youngs_modulus_mpa)}
    compartments = [c if c.meniscus is None else c.model_copy(update={"meniscus": c.meniscus.model_copy(update=modulus)})
                    for c in contact.compartments]
    update = {"compartments": compartments}
    if contact.surfaces is not None:
        update["surfaces"] = contact.surfaces.model_copy(
            update={"menisci": [m.model_copy(update=modulus) for m in contact.surfaces.menisci]})
    surface = model.contact
    horn = foundation_modulus(float(youngs_modulus_mpa) * 1e6, contact.poisson_ratio)
    surface = replace(surface, face_modulus=np.where(surface.meniscal, horn, surface.face_modulus))
    spec = model.spec.model_copy(update={"contact": contact.model_copy(update=update)})
    return replace(model, spec=spec, contact=surface)


def _menisci(contact) -> list:
    """Every meniscus of a contact spec: an analytic compartment's horn or a measured rim's."""
    rims = contact.surfaces.menisci if contact.surfaces is not None else []
    return [c.meniscus for c in contact.compartments if c.meniscus is not None] + list(rims)


def with_muscle_activation(model: KneeModel, activation: np.ndarray) -> KneeModel:
    """The model with every muscle's activation set, in the muscles' order (one coordination
    of a gait instant): the fast variant, no recompilation; the spec is kept consistent."""
    activation = np.asarray(activation, dtype=float)
    if activation.shape != model.muscles.activation.shape or np.any(activation < 0) or np.any(activation > 1):
        raise ValueError(f"activation: {len(model.muscles.names)} values between 0 and 1")
    muscles = [m.model_copy(update={"activation": float(a)}) for m, a in zip(model.spec.muscles, activation,
                                                                              strict=True)]
    return replace(model, spec=model.spec.model_copy(update={"muscles": muscles}),
                   muscles=replace(model.muscles, activation=activation))


def weightless(model: KneeModel) -> KneeModel:
    """The model without gravity: for a load that already holds the shank's weight (the
    inverse dynamics of a gait trial)."""
    gravity = model.spec.gravity.model_copy(update={"orientation": "supported", "vector_m_per_s2": [0.0, 0.0, 0.0]})
    return replace(model, spec=model.spec.model_copy(update={"gravity": gravity}), gravity=np.zeros(3))


def with_activation(model: KneeModel, activation: dict[str, float]) -> KneeModel:
    """The model with the named muscles' activation set (their tone: a guarding patient)."""
    unknown = set(activation) - set(model.muscles.names)
    if unknown:
        raise KeyError(f"no muscles named {sorted(unknown)}")
    muscles = [m.model_copy(update={"activation": float(activation[m.name])}) if m.name in activation else m
               for m in model.spec.muscles]
    return with_spec(model, KneeSpec.model_validate(model.spec.model_copy(update={"muscles": muscles}).model_dump()))
