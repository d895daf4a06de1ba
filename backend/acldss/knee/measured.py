"""A measured knee: the bone and cartilage surfaces of the distal femur and proximal tibia and
the attachments of the Lenhart 2015 knee's ligament strands on them, read from the shape-model
folder (``shared/testdata/knee-ssm``: the mean knee and 20 cohort knees with the same vertices
in the same order, GPL-3.0; only numbers measured on them belong in this project's files).

Frames and axes are the model's: the femur frame is ``femur_distal_r``, the tibia frame
``tibia_proximal_r`` (they coincide with every knee coordinate at zero), x anterior, y superior,
z lateral (a right knee), millimetres.  The meshes are stored in the MRI's axes (x lateral,
y anterior, z superior); ``R @ p`` with ``R = MRI_TO_MODEL`` turns them into the model's.

Each strand's attachment is a vertex (``node``) of the mean's mesh, so the same index gives it
on every cohort knee.  The patellar strands (PT1-6, mPFL, lPFL) are left out: the model has no
patella.  Stiffness and slack length are the ``Blankevoort1991Ligament`` of the same name in
``lenhart2015.osim``; they belong to the Lenhart knee's own geometry, so on a shape-model knee a
strand's strain at the zero pose differs from the .osim's ``reference_strain``.

Two strands need more than a vertex:

* Fibular attachments (LCL1-4, PFL1-5): the meshes have no fibula, so the json moves the tibial
  node by ``shift`` = fractions of the tibia's anterior-posterior and mediolateral extents (the
  source's ``plot_knee_model``: ``p + shift * [tibiaAP, 0, tibiaML]`` on the mesh in OpenSim
  axes, the extents those of the knee's own tibial bone mesh).  That puts the points posterior
  and lateral of the tibia, within about 1-3 mm of the .osim's fibular points in x and z.  The
  json's own ``pts`` for these nine points are ``R @ (v + shift * extents)`` with the shift
  added in the MRI's axes before the rotation (medially and proximally, into the tibia), so they
  are not used.
* ITB1 runs pelvis -> greater trochanter (``femur_r``) -> Gerdy's tubercle: its two upper points
  have no mesh, so they are the .osim's, carried into the femur frame at the model's default hip
  pose (every coordinate zero); ``femur_mm`` is the trochanteric point and ``slack_length_mm``
  the .osim's less the fixed pelvis-trochanter segment.  Its tibial node lies on the tibial
  mesh, i.e. in ``tibia_proximal_r`` (the json's ``tibia_r`` label is not what its numbers are).
"""

from __future__ import annotations

import json
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np
import trimesh

from ..resources import checkout_shared

MRI_TO_MODEL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""Model axes from the meshes' MRI axes: (x lateral, y anterior, z superior) -> (x anterior,
y superior, z lateral)."""

FEMUR, TIBIA = "femur_distal_r", "tibia_proximal_r"
TIBIAL_SEGMENTS = (TIBIA, "tibia_r")
MM_PER_M = 1000.0

Mesh = tuple[np.ndarray, np.ndarray]
"""(vertices (V, 3) mm in the model's axes and the body's frame, faces (F, 3))."""


@dataclass(frozen=True)
class Strand:
    """One ligament strand: attachments in mm (femur point in the femur frame, tibia point in the
    tibia frame); ``linear_stiffness_n`` the slope of the force-strain line in N per unit strain
    (OpenSim's "force/strain": N, not N/m); ``slack_length_mm`` the length where force begins;
    ``reference_strain`` the json's strain at the reference pose."""

    name: str
    group: str
    femur_mm: tuple[float, float, float]
    tibia_mm: tuple[float, float, float]
    linear_stiffness_n: float
    slack_length_mm: float
    reference_strain: float


@dataclass(frozen=True, eq=False)
class MeasuredKnee:
    """A knee of the shape model: its four surfaces, its strands, and where it came from."""

    name: str
    femur: Mesh
    femoral_cartilage: Mesh
    tibia: Mesh
    tibial_cartilage: Mesh
    strands: tuple[Strand, ...]
    source: str

    def strand(self, name: str) -> Strand:
        return next(s for s in self.strands if s.name == name)

    def group(self, group: str) -> tuple[Strand, ...]:
        return tuple(s for s in self.strands if s.group == group)


def mesh_files(folder: Path, knee: str) -> dict[str, Path]:
    """The four PLY files of ``knee`` ("mean" or a cohort name, S001-S020)."""
    folder = Path(folder)
    if knee == "mean":
        stems = {"femur": "mean_Femur", "femoral_cartilage": "mean_Femur_Cartilage",
                 "tibia": "mean_Tibia_shifted", "tibial_cartilage": "mean_Tibia_Cartilage_shifted"}
        return {part: folder / "mean" / f"{stem}.ply" for part, stem in stems.items()}
    stems = {"femur": "Femur", "femoral_cartilage": "Femur_Cartilage", "tibia": "Tibia", "tibial_cartilage": "Tibia_Cartilage"}
    return {part: folder / "cohort" / f"{knee}_{stem}.ply" for part, stem in stems.items()}


def _read_mesh(path: Path) -> Mesh:
    if not path.is_file():
        raise FileNotFoundError(f"no mesh {path}")
    mesh = trimesh.load(path, process=False)  # process=False keeps the vertex order the nodes index
    vertices = np.asarray(mesh.vertices, dtype=float) @ MRI_TO_MODEL.T
    faces = np.asarray(mesh.faces, dtype=np.int64)
    vertices.setflags(write=False)
    faces.setflags(write=False)
    return vertices, faces


def citation(folder: Path) -> str:
    """The shape model's citation: the README's quoted reference."""
    lines = [line[1:].strip() for line in (Path(folder) / "README.md").read_text().splitlines() if line.startswith(">")]
    if not lines:
        raise ValueError(f"{folder}/README.md quotes no citation")
    return " ".join(lines)


def _frame_offset_m(root: ET.Element, joint: str) -> np.ndarray:
    """The translation of ``joint``'s parent offset frame: where the child body's origin sits
    in the parent body at the joint's zero (its child frame is the body itself, no rotation)."""
    frame = root.find(f".//JointSet/objects/*[@name='{joint}']/frames/PhysicalOffsetFrame")
    if np.any(np.array(frame.findtext("orientation").split(), float)):
        raise ValueError(f"{joint}: a rotated offset frame is not handled")
    return np.array(frame.findtext("translation").split(), float)


def _to_femur_frame_mm(root: ET.Element, body: str, location_m: np.ndarray) -> np.ndarray:
    """A point fixed on ``body`` (femur_distal_r, femur_r or pelvis) in the femur frame, with the
    hip at the model's default pose (every coordinate zero: femur_r's frame is the hip's
    ``pelvis_offset``)."""
    chain = {FEMUR: [], "femur_r": ["femur_femur_distal_r"], "pelvis": ["hip_r", "femur_femur_distal_r"]}[body]
    point = np.asarray(location_m, float)
    for joint in chain:
        point = point - _frame_offset_m(root, joint)
    return point * MM_PER_M


def _ligament(root: ET.Element, name: str) -> ET.Element:
    found = [e for e in root.iter("Blankevoort1991Ligament") if e.get("name") == name]
    if len(found) != 1:
        raise ValueError(f"the .osim has {len(found)} Blankevoort1991Ligament named {name}")
    return found[0]


def _group(name: str) -> str:
    """A strand's bundle for a surgeon: its name less the fibre number (ACLam3 -> ACLam)."""
    return re.sub(r"\d+$", "", name)


def _tibial_point(entry: dict, tibia_vertices: np.ndarray) -> np.ndarray:
    j = next(i for i, segment in enumerate(entry["segment"]) if segment in TIBIAL_SEGMENTS)
    point = tibia_vertices[entry["node"][j]].copy()
    if entry["shift"]:
        extent = tibia_vertices.max(axis=0) - tibia_vertices.min(axis=0)
        point += np.asarray(entry["shift"][j], float) * np.array([extent[0], 0.0, extent[2]])
    return point


def _femoral_side(entry: dict, femur_vertices: np.ndarray, ligament: ET.Element, root: ET.Element) -> tuple[np.ndarray, float]:
    """The strand's last point above the tibia in the femur frame, and the length of the fixed
    path before it (mm): zero for a two-point strand."""
    if entry["segment"][0] == FEMUR and entry["node"][0] is not None:
        return femur_vertices[entry["node"][0]], 0.0
    upper = [(p.findtext("socket_parent_frame").rsplit("/", 1)[-1], np.array(p.findtext("location").split(), float))
             for p in ligament.iter("PathPoint")][:-1]
    points = np.array([_to_femur_frame_mm(root, body, location) for body, location in upper])
    return points[-1], float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


CHECKOUT_SHAPE_MODEL = checkout_shared("knee-ssm")  # None for an installed wheel: ACLDSS_SHAPE_MODEL names it


def shape_model_folder() -> Path:
    """The shape model's folder: ``ACLDSS_SHAPE_MODEL``, else the shared data beside a source checkout;
    an installed wheel has no default, and says so."""
    if value := os.environ.get("ACLDSS_SHAPE_MODEL"):
        return Path(value)
    if CHECKOUT_SHAPE_MODEL is None:
        raise ValueError("shape-model: an installed acldss has no default shape model: set ACLDSS_SHAPE_MODEL to "
                         "its folder (knee-ssm) or give --shape-model")
    return CHECKOUT_SHAPE_MODEL


def load_measured_knee(folder: Path, knee: str = "mean", osim: Path | None = None) -> MeasuredKnee:
    """The shape model's ``knee`` ("mean", or a cohort knee "S001".."S020", whose meshes share the
    mean's vertex order, so the mean's nodes are its attachments): its surfaces and its strands,
    with the parameters of ``osim`` (default: ``lenhart2015.osim`` in ``../gait`` beside the
    folder, as the folder's README places it)."""
    folder = Path(folder)
    osim = Path(osim) if osim is not None else folder.parent / "gait" / "lenhart2015.osim"
    meshes = {part: _read_mesh(path) for part, path in mesh_files(folder, knee).items()}
    if knee != "mean":
        for part, path in mesh_files(folder, "mean").items():
            expected = len(_read_mesh(path)[0])
            if len(meshes[part][0]) != expected:
                raise ValueError(f"{knee}'s {part} has {len(meshes[part][0])} vertices, the mean's {expected}: not the same order")
    entries = json.loads((folder / "mean" / "mean_ligaments.json").read_text())
    root = ET.parse(osim).getroot()
    strands = []
    for entry in entries:
        if "patella_r" in entry["segment"]:
            continue  # no patella in the model
        ligament = _ligament(root, entry["name"])
        femur_mm, fixed_mm = _femoral_side(entry, meshes["femur"][0], ligament, root)
        strands.append(Strand(
            name=entry["name"], group=_group(entry["name"]),
            femur_mm=tuple(float(v) for v in femur_mm),
            tibia_mm=tuple(float(v) for v in _tibial_point(entry, meshes["tibia"][0])),
            linear_stiffness_n=float(ligament.findtext("linear_stiffness")),
            slack_length_mm=float(ligament.findtext("slack_length")) * MM_PER_M - fixed_mm,
            reference_strain=float(entry["ReferenceStrain"])))
    return MeasuredKnee(name=knee, strands=tuple(strands), source=citation(folder), **meshes)


def cartilage_thickness_mm(cartilage: Mesh, bone: Mesh) -> np.ndarray:
    """Each cartilage vertex's distance to the bone surface (mm): the exact point-triangle
    distance (libigl's AABB tree).  The shape model's cartilage is the articular surface only,
    so this is the cartilage's thickness there; a vertex the model puts inside the bone gets its
    distance too, not a negative thickness."""
    squared, _, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(cartilage[0]), np.ascontiguousarray(bone[0]),
                                                    np.ascontiguousarray(bone[1]))
    return np.sqrt(squared)
