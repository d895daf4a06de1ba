"""The knee model file: a declarative, versioned TOML document validated on load.

Units are in the key names (``_mm``, ``_deg``, ``_n``, ``_kg``...); the engine converts
to SI when it compiles the file (see ``model.py``).  Numbers taken from the literature
carry a ``source`` next to them.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Literal

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..resources import KNEE_MODELS

SCHEMA_VERSION = 1

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]

ROTATIONS = ("flexion", "adduction", "internal_rotation")
TRANSLATIONS = ("anterior", "superior", "lateral")


MAX_REFERENCE_STRAIN = 0.5  # a bundle 50 % beyond its zero-load length at extension is no ligament

class ClosedModel(BaseModel):
    """Refuses unknown fields: a misspelt key is an error, never silently ignored."""

    model_config = ConfigDict(extra="forbid")


class SpecPart(ClosedModel):
    """A part of a model file: closed, frozen (a compiled model is never edited) and finite."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @field_validator("*", mode="after")
    @classmethod
    def _finite(cls, value):
        for x in value if isinstance(value, list) else [value]:
            if isinstance(x, float) and not math.isfinite(x):
                raise ValueError("must be a finite number")
        return value


class ReferenceSubject(SpecPart):
    """The body size the generic geometry stands for (scaling starts from it)."""

    height_m: Positive
    mass_kg: Positive
    source: str = ""


class Tibia(SpecPart):
    """Tibia with the shank and foot rigidly attached (ankle held neutral)."""

    mass_kg: Positive
    com_mm: Vec3
    inertia_kg_m2: Annotated[list[float], Field(min_length=6, max_length=6)] = Field(
        description="about the centre of mass, tibia axes: Ixx, Iyy, Izz, Ixy, Ixz, Iyz"
    )
    source: str = ""


class Coordinate(SpecPart):
    name: str
    range: Annotated[list[float], Field(min_length=2, max_length=2)]
    unit: Literal["deg", "mm"]
    damping: NonNegative = Field(description="N·s/m for translations, N·m·s/rad for rotations")

    @model_validator(mode="after")
    def _range_ordered(self):
        if not self.range[0] < self.range[1]:
            raise ValueError("range must be [lower, upper] with lower < upper")
        return self


class Joint(SpecPart):
    coordinates: list[Coordinate]
    reference_pose: str = "all six coordinates zero: full extension"

    @model_validator(mode="after")
    def _grood_suntay(self):
        names = tuple(c.name for c in self.coordinates)
        if names != ROTATIONS + TRANSLATIONS:
            raise ValueError(f"coordinates must be, in Grood-Suntay order, {list(ROTATIONS + TRANSLATIONS)}")
        for c in self.coordinates:
            want = "deg" if c.name in ROTATIONS else "mm"
            if c.unit != want:
                raise ValueError(f"coordinate {c.name} must be in {want}")
        return self


class PathPoint(SpecPart):
    body: Literal["femur", "tibia", "patella"]
    point_mm: Vec3 | None = Field(default=None, description="in the body's frame; none for the patella")

    @model_validator(mode="after")
    def _point_given(self):
        if (self.body == "patella") != (self.point_mm is None):
            raise ValueError("point_mm is required on femur and tibia, and not allowed on the patella")
        return self


class Bundle(SpecPart):
    """A ligament bundle (or graft): a Blankevoort 1991 spring along a path."""

    name: str
    femur_mm: Vec3
    tibia_mm: Vec3
    via: list[PathPoint] = Field(default_factory=list, description="from the femur towards the tibia")
    stiffness_n: Positive = Field(description="force per unit strain (k of eq. 3.1)")
    reference_strain: Annotated[float, Field(ge=-MAX_REFERENCE_STRAIN, le=MAX_REFERENCE_STRAIN)]
    reference_length_mm: Positive | None = Field(
        default=None, description="length at the reference pose; default: the path's length there"
    )
    damping_n_s: NonNegative = 0.003
    group: str = Field(default="", description="the surgeon's bundle this strand belongs to (a measured knee's "
                                               "ACLam1..6 are the aACL); empty: the bundle is its own")
    source: str = ""

    @field_validator("via")
    @classmethod
    def _no_patella(cls, via):
        if any(p.body == "patella" for p in via):
            raise ValueError("a ligament cannot pass through the patella")
        return via


class MeniscalHorn(SpecPart):
    """A meniscus' horn as a wedge of elastic foundation on the plateau's rim: a sector of
    the rim centred on the plateau's posterior (or anterior) point, ``width_mm`` inward
    from the rim, rising from ``inner_height_mm`` at its free edge to ``rim_height_mm`` at
    the rim.  Its whole closed surface carries springs (as OpenSim's elastic foundation
    does on a contact mesh), so the condyle meets its free edge and climbs its slope."""

    position: Literal["posterior", "anterior"] = "posterior"
    arc_deg: Annotated[float, Field(gt=0, le=180)] = Field(description="the sector's angle about the plateau centre")
    width_mm: Positive
    inner_height_mm: NonNegative
    rim_height_mm: Positive
    youngs_modulus_mpa: Positive
    thickness_mm: Positive = Field(description="the foundation's thickness: the meniscus' own height")
    radial_divisions: Annotated[int, Field(ge=1, le=40)] = 6
    arc_divisions: Annotated[int, Field(ge=2, le=80, multiple_of=2)] = 16  # even: a mirror-symmetric mesh
    source: str = ""


class CondyleFacet(SpecPart):
    """The medial condyle's distal "extension facet": a sagittal arc of a larger radius than
    the posterior "flexion facet" (the condyle sphere; Iwaki, Pinskerova & Freeman 2000).
    The facet is a torus about the femur's medio-lateral axis through ``center_mm``, its
    sagittal radius ``radius_mm`` and its coronal radius the condyle sphere's, limited to
    the arc in front of the line through both centres; the sphere holds the arc behind it.
    The two arcs are internally tangent where that line meets the surface (the junction),
    so the surface has no step and no kink there."""

    center_mm: Vec3 = Field(description="femur frame: the facet's sagittal centre")
    radius_mm: Positive = Field(description="sagittal radius")
    source: str = ""


def tangent_facet_center(condyle_center_mm, condyle_radius_mm: float, facet_radius_mm: float,
                         junction_deg: float) -> list[float]:
    """The facet centre whose arc meets the condyle sphere ``junction_deg`` behind straight
    down (femur frame, seen from lateral) and is tangent to it there."""
    offset, angle = facet_radius_mm - condyle_radius_mm, math.radians(junction_deg)
    c = condyle_center_mm
    return [c[0] + offset * math.sin(angle), c[1] + offset * math.cos(angle), c[2]]


TANGENCY_MM = 1e-3  # how far a facet's centre may sit from tangency with its condyle sphere


class Eminence(SpecPart):
    """The intercondylar tubercle at a plateau's inner edge (the side towards the other
    compartment): over the plateau's last ``width_mm`` the surface rises by up to
    ``height_mm`` in a cosine ramp, level where it begins, centred on the plateau's
    anteroposterior middle as the tubercles are.  A condyle sliding towards the notch
    climbs it: the bony stop to medio-lateral translation that a knee with slack
    collaterals still has."""

    height_mm: Positive
    width_mm: Positive
    source: str = ""


class Compartment(SpecPart):
    """One tibiofemoral compartment: a spherical condyle on a sloped, dished plateau."""

    name: str
    condyle_center_mm: Vec3 = Field(description="centre of the condyle's cartilage sphere, femur frame")
    condyle_radius_mm: Positive
    plateau_center_mm: Vec3 = Field(description="centre of the plateau cartilage surface, tibia frame")
    plateau_ap_mm: Positive
    plateau_ml_mm: Positive
    plateau_dish_radius_mm: float = Field(
        description="radius of the plateau's spherical dish: >0 concave, <0 convex, 0 flat"
    )

    posterior_slope_deg: Annotated[float, Field(ge=-5, le=20)]
    mesh_divisions: Annotated[int, Field(ge=4, le=80, multiple_of=2)] = 20  # even: a mirror-symmetric mesh
    meniscus: MeniscalHorn | None = None
    extension_facet: CondyleFacet | None = None
    eminence: Eminence | None = None
    source: str = ""

    @model_validator(mode="after")
    def _dish_fits(self):
        r = abs(self.plateau_dish_radius_mm)
        if r and r <= max(self.plateau_ap_mm, self.plateau_ml_mm) / 2:
            raise ValueError("plateau_dish_radius_mm must exceed half the plateau size (or be 0)")
        if self.meniscus is not None and self.meniscus.width_mm >= min(self.plateau_ap_mm, self.plateau_ml_mm) / 2:
            raise ValueError("meniscus.width_mm must be less than half the plateau's smaller dimension")
        if self.eminence is not None and self.eminence.width_mm >= self.plateau_ml_mm / 2:
            raise ValueError("eminence.width_mm must be less than half the plateau's width")
        if self.meniscus is not None and self.meniscus.inner_height_mm > self.meniscus.rim_height_mm:
            raise ValueError("meniscus.inner_height_mm must not exceed rim_height_mm")
        if self.extension_facet is not None:
            self._facet_is_tangent(self.extension_facet)
        return self

    def _facet_is_tangent(self, facet: CondyleFacet):
        offset = [f - c for f, c in zip(facet.center_mm, self.condyle_center_mm, strict=True)]
        if facet.radius_mm <= self.condyle_radius_mm:
            raise ValueError("extension_facet.radius_mm must exceed condyle_radius_mm")
        if abs(offset[2]) > TANGENCY_MM:
            raise ValueError("extension_facet.center_mm must lie in the condyle centre's sagittal plane (same z)")
        if abs(math.hypot(offset[0], offset[1]) - (facet.radius_mm - self.condyle_radius_mm)) > TANGENCY_MM:
            raise ValueError("extension_facet.center_mm must lie radius_mm - condyle_radius_mm from the condyle "
                             "centre: the facet's arc is tangent to the sphere where they meet")


class MeshFile(SpecPart):
    """A surface mesh the model reads (PLY, STL or OBJ, mm): a path relative to the models'
    folder (``models/knee``) or absolute, and the SHA-256 of its bytes, checked when the
    model is compiled, so a model's content hash covers its surfaces too."""

    path: str
    sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]


class RimMeniscus(SpecPart):
    """A meniscus on a measured plateau's real rim (``knee/menisci.py``): a wedge following the
    cartilage's outer edge, its periphery ``extrusion_mm`` outside it and its free edge
    ``width`` inside the periphery, its top rising from the cartilage at the free edge to
    ``height`` above it at the periphery; anterior horn, body and posterior horn at the
    start, middle and end of its arc, which leaves open the ``gap_deg`` facing the notch
    (where the horns insert).  Its faces carry the foundation, ``height`` thick."""

    compartment: Literal["medial", "lateral"]
    width_mm: Annotated[list[Positive], Field(min_length=3, max_length=3)] = Field(
        description="anterior horn, body, posterior horn")
    height_mm: Annotated[list[Positive], Field(min_length=3, max_length=3)] = Field(
        description="peripheral height: anterior horn, body, posterior horn")
    extrusion_mm: NonNegative = 0.0
    gap_deg: Annotated[float, Field(ge=0, lt=180)]
    youngs_modulus_mpa: Positive
    source: str = ""


class MeasuredSurfaces(SpecPart):
    """A measured knee's articular surfaces: the femoral cartilage's outer surface meets the
    tibial cartilage's faces, which carry the foundation (``field_contact``); each face's
    foundation is as thick as both cartilages there (each measured to its bone)."""

    femur: MeshFile = Field(description="the femoral bone, femur frame")
    femoral_cartilage: MeshFile = Field(description="its articular cartilage's outer surface, an open shell")
    tibia: MeshFile = Field(description="the tibial bone, tibia frame")
    tibial_cartilage: MeshFile = Field(description="both plateaus' cartilage")
    axes: Literal["model", "mri"] = Field(description="model: x anterior, y superior, z lateral; mri (the shape "
                                                      "model's): x lateral, y anterior, z superior")
    field_spacing_mm: Annotated[float, Field(gt=0.1, le=2.0)] = 0.5
    menisci: list[RimMeniscus] = Field(default_factory=list)
    source: str = ""


class Contact(SpecPart):
    law: Literal["linear", "nonlinear"] = "linear"
    youngs_modulus_mpa: Positive
    poisson_ratio: Annotated[float, Field(ge=0, lt=0.5)]
    thickness_mm: Positive = Field(description="lumped cartilage thickness of both surfaces (analytic condyles)")
    dissipation_s_per_m: NonNegative = Field(description="Hunt-Crossley c: p = p_elastic (1 + 1.5 c d')")
    compartments: list[Compartment] = Field(default_factory=list)
    surfaces: MeasuredSurfaces | None = Field(default=None, description="a measured knee's surfaces, in place of "
                                                                        "the compartments' analytic condyles")
    source: str = ""

    @model_validator(mode="after")
    def _one_geometry(self):
        if (self.surfaces is None) == (not self.compartments):
            raise ValueError("give compartments (analytic condyles) or surfaces (a measured knee), not both or neither")
        return self


class Patella(SpecPart):
    """The patella as a point moving on a circle about a femoral axis parallel to z.

    Not a body: its angle is a fixed fraction of knee flexion, as OpenSim's gait models
    move the quadriceps' patellar path point with the knee angle.
    """

    center_mm: Vec3
    radius_mm: Positive
    angle_at_extension_deg: float = Field(description="from +x towards +y, seen from lateral")
    rotation_per_flexion: Annotated[float, Field(gt=0, le=1.5)]
    source: str = ""


class WrapCylinder(SpecPart):
    """A cylinder fixed to the femur, axis along its medio-lateral z, over which the path's
    femur-to-tibia segment wraps where the straight line would cut it (OpenSim's
    WrapCylinder): the hamstrings and gastrocnemius over the posterior condyles."""

    center_mm: Vec3 = Field(description="a point on the axis, femur frame")
    radius_mm: Positive
    side: Literal["posterior", "anterior"] = Field(
        "posterior", description="the side of the axis the path passes, going from the femur to the tibia")
    source: str = ""


class Muscle(SpecPart):
    """Hill-type musculotendon unit, rigid tendon, Thelen 2003 force-length curves."""

    name: str
    path: list[PathPoint] = Field(min_length=2)
    wrap: WrapCylinder | None = None
    max_isometric_force_n: Positive
    optimal_fiber_length_mm: Positive
    tendon_slack_length_mm: Positive
    pennation_deg: Annotated[float, Field(ge=0, lt=60)]
    activation: Annotated[float, Field(ge=0, le=1)] = 0.02
    source: str = ""

    @model_validator(mode="after")
    def _crosses_knee(self):
        bodies = {p.body for p in self.path}
        if "tibia" not in bodies or not bodies & {"femur", "patella"}:
            raise ValueError("path must join the femur (or patella) to the tibia")
        crossings = sum({a.body, b.body} == {"femur", "tibia"} for a, b in zip(self.path, self.path[1:], strict=False))
        if self.wrap is not None and crossings != 1:
            raise ValueError("wrap: the path must have exactly one segment from a femur point to a tibia point")
        return self


class Landmarks(SpecPart):
    """Named tibial points for loads and measurements (tibia frame)."""

    lachman_load_mm: Vec3 = Field(description="posterior proximal tibia, where the examiner pulls")
    arthrometer_mm: Vec3 = Field(description="tibial tubercle, where a KT-1000 reads translation")


class Gravity(SpecPart):
    orientation: str = "supine"
    vector_m_per_s2: Vec3 = Field(description="gravity in the femur frame")


MENISCUS_PARAMETER = "meniscus.youngs_modulus_mpa"  # a posterior's name for the horns' fitted modulus


class Posterior(SpecPart):
    """What the calibration leaves uncertain: a Gaussian over the fitted bundles'
    (ln stiffness, reference strain), in ``parameters``' order (``"aPCL.stiffness_n"``,
    ..., then the reference strains, then ``MENISCUS_PARAMETER``'s logarithm where the
    horns were fitted), about the model's own values."""

    method: str = Field(description="how it was obtained, e.g. Laplace at the optimum")
    parameters: list[str]
    covariance: list[list[float]] = Field(description="of ln(stiffness / N), reference strain and ln(modulus / MPa)")

    @model_validator(mode="after")
    def _square(self):
        n = len(self.parameters)
        if len(self.covariance) != n or any(len(row) != n for row in self.covariance):
            raise ValueError(f"covariance: must be {n} x {n}, one row and column per parameter")
        return self


class Provenance(SpecPart):
    """Where a calibrated model came from: enough to reproduce it."""

    acldss_version: str
    created: str = Field(description="ISO 8601 date and time (UTC)")
    generic_model_hash: str
    inputs_hash: str = Field(description="SHA-256 of the calibration inputs (patient, MRI, Lachman tests)")
    solver: str
    objective_mm2: float = Field(description="eq. 3.7 at the optimum")
    rms_mm: float
    posterior: Posterior | None = None


class KneeSpec(SpecPart):
    schema_version: Literal[1]
    name: str
    side: Literal["right", "left"]
    reference_subject: ReferenceSubject
    tibia: Tibia
    joint: Joint
    ligaments: list[Bundle]
    contact: Contact
    patella: Patella
    muscles: list[Muscle]
    landmarks: Landmarks
    gravity: Gravity
    provenance: Provenance | None = None

    @model_validator(mode="after")
    def _unique_names(self):
        for what, items in (("ligaments", self.ligaments), ("muscles", self.muscles)):
            names = [i.name for i in items]
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise ValueError(f"{what}: duplicate names {dup}")
        return self


class ModelFileError(ValueError):
    """A model file that cannot be used; ``problems`` holds one line per problem."""

    def __init__(self, path: str, problems: list[str]):
        self.problems = problems
        super().__init__(f"{path}: " + "; ".join(problems))


def parse_spec(data: dict, origin: str = "<model>") -> KneeSpec:
    try:
        return KneeSpec.model_validate(data)
    except ValidationError as err:
        problems = []
        for e in err.errors():
            where = ".".join(str(p) for p in e["loc"]) or "(file)"
            problems.append(f"{where}: {e['msg']}")
        raise ModelFileError(origin, problems) from None


def load_spec(path: str | Path) -> KneeSpec:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ModelFileError(str(path), ["file not found"]) from None
    except tomllib.TOMLDecodeError as err:
        raise ModelFileError(str(path), [f"not valid TOML: {err}"]) from None
    return parse_spec(data, str(path))


# the generic knee every patient's is personalised from (the API's and CLI's "generic" model)
DEFAULT_MODEL = KNEE_MODELS / "anatomic.toml"
# the first round's knee (one sphere per condyle, no meniscal horn), kept for comparison
SPHERICAL_MODEL = DEFAULT_MODEL.with_name("spherical.toml")


def _without_none(value):
    if isinstance(value, dict):
        return {k: _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_without_none(v) for v in value]
    return value


def dumps_spec(spec: KneeSpec) -> str:
    """The model file's text."""
    return tomli_w.dumps(_without_none(spec.model_dump(mode="json")))


def loads_spec(text: str, origin: str = "<model>") -> KneeSpec:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ModelFileError(origin, [f"not TOML: {err}"]) from None
    return parse_spec(data, origin)


def write_spec(spec: KneeSpec, path: str | Path, comment: str = "") -> None:
    """Write a model file (``comment``'s lines first, each as a TOML comment); written to a
    temporary file first, so an existing file is either replaced whole or left as it was."""
    path = Path(path)
    text = "".join(f"# {line}".rstrip() + "\n" for line in comment.splitlines()) + dumps_spec(spec)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(text)
    temporary.replace(path)
