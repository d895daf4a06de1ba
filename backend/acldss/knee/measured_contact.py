"""A measured knee's contact surface, compiled from its model file's meshes: the femoral
cartilage's distance field (``surface_field``) and the tibial cartilage's faces, each face's
foundation as thick as both cartilages where it is (the tibial one under the face, the
femoral one opposite it at the reference pose, each measured to its own bone)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import igl
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..resources import KNEE_MODELS
from .contact import ContactSurface
from .foundation import foundation_modulus
from .measured import MRI_TO_MODEL
from .menisci import rim_meniscus
from .schema import Contact, MeshFile
from .surface_field import field_for_mesh

MODELS_DIR = KNEE_MODELS
MM = 1e-3
MIN_THICKNESS_MM = 0.5  # a face over a cartilage edge measures almost none: the foundation needs some


def mesh_path(mesh: MeshFile) -> Path:
    path = Path(mesh.path)
    return path if path.is_absolute() else MODELS_DIR / path


def read_mesh(mesh: MeshFile, axes: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices mm in the model's axes, faces) of a model file's mesh, its bytes checked
    against the file's SHA-256 (a changed surface is a different knee)."""
    path = mesh_path(mesh)
    data = path.read_bytes()
    if hashlib.sha256(data).hexdigest() != mesh.sha256:
        raise ValueError(f"{path}: the mesh's SHA-256 is not the model file's: the surface has changed")
    loaded = trimesh.load(path, process=False)
    vertices = np.asarray(loaded.vertices, dtype=float)
    if axes == "mri":
        vertices = vertices @ MRI_TO_MODEL.T
    return vertices, np.asarray(loaded.faces, dtype=np.int64)


COMPARTMENTS = ("medial", "lateral")  # the compartment labels' order: medial 0, lateral 1


def plateau_mesh(cartilage: tuple[np.ndarray, np.ndarray], chosen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``chosen`` faces of the tibial cartilage as a mesh of their own (its vertices renumbered)."""
    faces = cartilage[1][chosen]
    used = np.unique(faces)
    renumber = np.full(len(cartilage[0]), -1)
    renumber[used] = np.arange(len(used))
    return cartilage[0][used], renumber[faces]


def _distance_to(points: np.ndarray, surface: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    squared, _, _ = igl.point_mesh_squared_distance(points, surface[0], surface[1])
    return np.sqrt(squared)


def femoral_ceiling(femoral: tuple[np.ndarray, np.ndarray]):
    """The height (y, mm) of the femoral cartilage's lowest surface over tibia-frame (x, z)
    points at the reference pose (NaN where a vertical line misses it): the room a meniscus has."""
    corners = femoral[0][femoral[1]]  # (F, 3, 3)
    flat = corners[:, :, [0, 2]]
    reach = np.linalg.norm(flat - flat.mean(axis=1, keepdims=True), axis=2).max()
    tree = cKDTree(flat.mean(axis=1))

    def ceiling(xz: np.ndarray) -> np.ndarray:
        height = np.full(len(xz), np.nan)
        for i, near in enumerate(tree.query_ball_point(xz, reach)):
            a, b, c = (flat[near, k] for k in range(3))
            v0, v1, v2 = b - a, c - a, xz[i] - a
            det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                u = (v2[:, 0] * v1[:, 1] - v2[:, 1] * v1[:, 0]) / det
                v = (v0[:, 0] * v2[:, 1] - v0[:, 1] * v2[:, 0]) / det
            inside = (u >= 0) & (v >= 0) & (u + v <= 1)
            if inside.any():
                y = corners[near][inside][:, :, 1]
                height[i] = (y[:, 0] + u[inside] * (y[:, 1] - y[:, 0]) + v[inside] * (y[:, 2] - y[:, 0])).min()
        return height

    return ceiling


def posterior_condyle_centres(cartilage: np.ndarray) -> np.ndarray:
    """(2,3) mm: the centres of the spheres fitted (least squares) to the femoral cartilage
    behind the femur frame's origin, medial (z < 0) and lateral: the condyles' flexion facets,
    which the femur turns about in flexion (Iwaki et al. 2000; the analytic knees' spheres)."""
    centres = []
    for side in (-1.0, 1.0):
        points = cartilage[(cartilage[:, 0] < 0.0) & (side * cartilage[:, 2] > 0.0)]
        # |p - c|^2 = r^2 is linear in (c, r^2 - |c|^2)
        a = np.column_stack([2.0 * points, np.ones(len(points))])
        solution = np.linalg.lstsq(a, (points ** 2).sum(axis=1), rcond=None)[0]
        centres.append(solution[:3])
    return np.array(centres)


def measured_contact(contact: Contact) -> ContactSurface:
    s = contact.surfaces
    femur, femoral = read_mesh(s.femur, s.axes), read_mesh(s.femoral_cartilage, s.axes)
    tibia, tibial = read_mesh(s.tibia, s.axes), read_mesh(s.tibial_cartilage, s.axes)
    faces = tibial[0][tibial[1]]
    centroids = faces.mean(axis=1)
    areas = 0.5 * np.linalg.norm(np.cross(faces[:, 1] - faces[:, 0], faces[:, 2] - faces[:, 0]), axis=1)
    femoral_thickness = _distance_to(femoral[0], femur)
    opposite = cKDTree(femoral[0]).query(centroids)[1]
    thickness = np.maximum(_distance_to(centroids, tibia) + femoral_thickness[opposite], MIN_THICKNESS_MM)
    # each plateau a compartment: its faces grouped into cells on their own
    labels = trimesh.graph.connected_component_labels(trimesh.Trimesh(*tibial, process=False).face_adjacency,
                                                      node_count=len(tibial[1]))
    lateral = {label: centroids[labels == label, 2].mean() > 0.0 for label in np.unique(labels)}
    compartment = np.array([1 if lateral[label] else 0 for label in labels])
    modulus = foundation_modulus(contact.youngs_modulus_mpa * 1e6, contact.poisson_ratio)
    faces = [(centroids, areas, compartment, np.full(len(areas), modulus), thickness, np.zeros(len(areas), bool))]
    for meniscus in s.menisci:
        k = COMPARTMENTS.index(meniscus.compartment)
        plateau = plateau_mesh(tibial, compartment == k)
        vertices, triangles, height = rim_meniscus(meniscus, *plateau, notch_direction=-1.0 if k == 1 else 1.0,
                                                   ceiling=femoral_ceiling(femoral))
        corners = vertices[triangles]
        horn = foundation_modulus(meniscus.youngs_modulus_mpa * 1e6, contact.poisson_ratio)
        faces.append((corners.mean(axis=1), 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                                                          corners[:, 2] - corners[:, 0]), axis=1),
                      np.full(len(triangles), k), np.full(len(triangles), horn), height, np.ones(len(triangles), bool)))
    centroids, areas, compartment, face_modulus, thickness, meniscal = (np.concatenate(part) for part in zip(*faces, strict=True))
    none = np.zeros((0, 3))
    return ContactSurface(
        centroids=centroids * MM, areas=areas * MM * MM, compartment=compartment,
        sphere_centers=none, sphere_radii=np.zeros(0), major_radii=np.zeros(0), gate_points=none, gate_normals=none,
        modulus=modulus, thickness=float(np.median(thickness)) * MM, nonlinear=contact.law == "nonlinear",
        dissipation=contact.dissipation_s_per_m, face_modulus=face_modulus,
        face_thickness=thickness * MM, meniscal=meniscal,
        field=field_for_mesh(femoral[0] * MM, femoral[1], spacing_m=s.field_spacing_mm * MM),
        condyle_centres=posterior_condyle_centres(femoral[0]) * MM)
