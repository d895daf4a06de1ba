"""A condyle's cartilage surface as a closed triangle mesh, for simulators (OpenSim) that
have no torus among their contact geometries.

A two-arc condyle (a compartment with an ``extension_facet``) is the engine's pair of
bodies (``model.two_arcs``): the flexion sphere behind the gate plane through its centre,
the facet's torus in front of it.  ``signed_distance`` measures a point against the arc
whose side of the gate it lies on, exactly as the engine gives each face to one body, so
minus it is the engine's depth.

The mesh is an icosphere about the sphere's centre with every vertex moved along its ray
onto that surface (the centre lies on the gate plane, so no ray changes arc; the surface is
star-shaped about it for a facet up to 1.5 times the sphere's radius, every ball of the
torus then holding the centre, and beyond that a ray takes its first crossing), then
lifted off it by the mean chord depth of its faces: a flat face between three surface
points lies inside a convex surface, on average by 3/4 of its centroid's depth, and a
tibial face pressing on it would read that much less than the engine.  Lifted, the faces
lie on the surface on average, and a coarser mesh gives the engine's contact (an elastic
foundation's cost grows with the mesh's faces).
"""

from __future__ import annotations

import numpy as np
import trimesh

from .model import two_arcs
from .schema import Compartment

MM = 1e-3
# icosphere subdivisions: 5,120 faces, 1.3 mm edges whose chords lie up to 17 um inside the
# 16 mm sphere; lifted, the exported knee's contact force is the engine's to 0.5 % (at 5
# subdivisions to 0.15 %, but each OpenSim step costs twice as much)
SUBDIVISIONS = 4
MEAN_CHORD = 0.75  # a flat face's mean depth below a quadratic surface, per its centroid's
SCAN_STEPS = 64  # samples along each ray before bisecting its first crossing
BISECTIONS = 50


def signed_distance(comp: Compartment, points_mm, inset_mm=0.0) -> np.ndarray:
    """Signed distance (mm; negative inside) of femur-frame points (N,3, mm) from the
    condyle's surface moved ``inset_mm`` (a number, or one per point) inwards, the arcs'
    centres kept and their radii less: the sphere's for a point behind the gate, the
    torus' for one in front of it."""
    points = np.atleast_2d(np.asarray(points_mm, dtype=float))
    center, tube = np.array(comp.condyle_center_mm), comp.condyle_radius_mm - np.asarray(inset_mm)
    to_sphere = np.linalg.norm(points - center, axis=1) - tube
    if comp.extension_facet is None:
        return to_sphere
    _, torus = two_arcs(comp)
    offset = points - torus.center_mm
    out = np.hypot(offset[:, 0], offset[:, 1]) - torus.major_mm  # from the torus' circle about z
    return np.where(_ahead(comp, points), np.hypot(out, offset[:, 2]) - tube, to_sphere)


def _ahead(comp: Compartment, points_mm: np.ndarray) -> np.ndarray:
    """Which points lie in front of the gate (on the facet's side); none without a facet."""
    if comp.extension_facet is None:
        return np.zeros(len(points_mm), bool)
    _, torus = two_arcs(comp)
    return (points_mm - torus.gate_mm) @ np.array(torus.gate_normal) >= 0.0


def _reach(comp: Compartment, directions: np.ndarray, inset_mm) -> np.ndarray:
    """How far (mm) each ray from the sphere's centre runs inside the surface moved
    ``inset_mm`` inwards: its first crossing, scanned and then bisected.  Nothing lies
    beyond the sphere's radius plus the torus circle's diameter (the centre is on that
    circle)."""
    center = np.array(comp.condyle_center_mm)
    facet = comp.extension_facet
    far = comp.condyle_radius_mm - np.min(inset_mm) + (2 * (facet.radius_mm - comp.condyle_radius_mm) if facet else 0)

    def outside(t):
        return signed_distance(comp, center + t[:, None] * directions, inset_mm) >= 0.0

    steps = np.linspace(0.0, far * (1 + 1e-9), SCAN_STEPS + 1)
    crossed = np.stack([outside(np.full(len(directions), t)) for t in steps[1:]], axis=1)
    high = steps[1:][np.argmax(crossed, axis=1)]
    low = high - steps[1]
    for _ in range(BISECTIONS):
        mid = 0.5 * (low + high)
        out = outside(mid)
        high, low = np.where(out, mid, high), np.where(out, low, mid)
    return 0.5 * (low + high)


def condyle_mesh(comp: Compartment, inset_mm: float = 0.0, subdivisions: int = SUBDIVISIONS) -> trimesh.Trimesh:
    """The condyle's surface (moved ``inset_mm`` inwards) as a closed, outward-facing mesh,
    metres, femur frame, whose faces lie on it on average: each vertex lifted by the mean
    chord depth of its faces that lie on one arc (a face across the gate spans both arcs,
    and its chord says nothing about either's curvature)."""
    sphere = trimesh.creation.icosphere(subdivisions)
    faces = sphere.faces
    directions = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    center = np.array(comp.condyle_center_mm)
    on_surface = center + _reach(comp, directions, inset_mm)[:, None] * directions
    chord = -MEAN_CHORD * signed_distance(comp, on_surface[faces].mean(axis=1), inset_mm)
    ahead = _ahead(comp, on_surface)[faces]
    one_arc = ahead.all(axis=1) | ~ahead.any(axis=1)
    n = len(directions)
    count = np.bincount(faces[one_arc].ravel(), minlength=n)
    lift = np.bincount(faces[one_arc].ravel(), np.repeat(chord[one_arc], 3), minlength=n) / np.maximum(count, 1)
    vertices = center + _reach(comp, directions, inset_mm - lift)[:, None] * directions
    return trimesh.Trimesh(vertices * MM, faces, process=False)
