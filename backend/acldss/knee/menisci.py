"""Menisci on a measured plateau's real rim (``schema.RimMeniscus``): the shape model has
none, and without them an ACL-deficient knee has nothing but the tibial eminences and the
collaterals to stop the condyles sliding off the back of the plateaus.

Each plateau's outline is the outer boundary of its cartilage seen from above (the tibia's
x-z plane).  Around the plateau's centre the meniscus runs along that outline through the
arc that leaves ``gap_deg`` open towards the notch (the other plateau's side): its anterior
horn at the arc's anterior end, its body opposite the notch, its posterior horn at the
posterior end, widths and heights interpolated along the arc between the three.  At each
of ARC_SAMPLES points of the outline the wedge's cross-section runs from the periphery
(``extrusion`` outside the outline, ``height`` thick) to the free edge (``width`` in from the
periphery), lying on the cartilage and thinning linearly to nothing, its top surface in
RADIAL_SAMPLES steps, each face's foundation as thick as the wedge there; the faces of that
top surface are what the femur meets.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

from .schema import RimMeniscus

ARC_SAMPLES = 48
RADIAL_SAMPLES = 5
MIN_HEIGHT_MM = 0.5  # the foundation's thickness at the free edge, where the wedge comes to nothing


def _outline(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The plateau's outer boundary, its vertices in order round the loop (the longest of
    the cartilage's boundary loops: holes in it are inner loops)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    loops = [np.array(entity.points) for entity in mesh.outline().entities]
    return vertices[max(loops, key=len)]


def _surface_height(vertices: np.ndarray):
    """The cartilage's height (y) over the x-z plane: linear inside its outline, nearest beyond."""
    xz, y = vertices[:, [0, 2]], vertices[:, 1]
    inside, outside = LinearNDInterpolator(xz, y), NearestNDInterpolator(xz, y)

    def height(points: np.ndarray) -> np.ndarray:
        h = inside(points)
        return np.where(np.isnan(h), outside(points), h)

    return height


def rim_meniscus(meniscus: RimMeniscus, vertices: np.ndarray, faces: np.ndarray, notch_direction: float,
                 ceiling=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices mm, faces, each face's foundation thickness mm) of the meniscus' top surface
    on the plateau whose cartilage is (``vertices``, ``faces``), tibia frame; the notch lies
    towards ``notch_direction`` (+1: +z) of the plateau.  ``ceiling`` (tibia-frame x, z points
    to the height of the femur's surface over each, NaN where there is none) caps the wedge:
    a meniscus fills the gap between the bones at the reference pose (as in an MRI), and a
    wedge of the published height standing into the condyle would lift the femur off the
    plateau and stretch every ligament."""
    rim = _outline(vertices, faces)
    centre = vertices[:, [0, 2]].mean(axis=0)
    offsets = rim[:, [0, 2]] - centre
    angle = np.arctan2(offsets[:, 1] * notch_direction, offsets[:, 0])  # 0 anterior, +90 deg towards the notch
    half_gap = np.radians(meniscus.gap_deg) / 2.0
    # the arc from the anterior end of the gap, away from the notch, round to its posterior end
    around = np.mod(np.pi / 2.0 - half_gap - angle, 2.0 * np.pi)
    span = 2.0 * np.pi - 2.0 * half_gap
    keep = around <= span
    order = np.argsort(around[keep])
    rim_xz, rim_y, t = rim[keep][order][:, [0, 2]], rim[keep][order][:, 1], around[keep][order] / span
    samples = np.linspace(0.0, 1.0, ARC_SAMPLES)
    along = np.column_stack([np.interp(samples, t, rim_xz[:, 0]), np.interp(samples, t, rim_xz[:, 1])])
    base = np.interp(samples, t, rim_y)
    width, height = (np.interp(samples, [0.0, 0.5, 1.0], values) for values in (meniscus.width_mm, meniscus.height_mm))
    outward = along - centre
    outward /= np.linalg.norm(outward, axis=1, keepdims=True)
    surface = _surface_height(vertices)
    edge = along + outward * (meniscus.extrusion_mm - width)[:, None]
    # where the cartilage's edge falls away (the lateral plateau's posterior slope) the wedge's
    # base stays level with the plateau at its free edge: it sits on the plateau, not down its side
    seat = np.maximum(base, surface(edge))
    points, thickness_at = [], []
    for r in np.linspace(0.0, 1.0, RADIAL_SAMPLES):  # 0 periphery, 1 free edge
        xz = along + outward * (meniscus.extrusion_mm - r * width)[:, None]
        under = seat if r == 0.0 else surface(xz)
        rise = (1.0 - r) * height  # tapering from the peripheral height to nothing at the free edge
        if ceiling is not None:
            room = ceiling(xz) - under
            rise = np.where(np.isnan(room), rise, np.clip(room, 0.0, rise))
        points.append(np.column_stack([xz[:, 0], under + rise, xz[:, 1]]))
        thickness_at.append(np.maximum(rise, MIN_HEIGHT_MM))
    grid = np.array(points)  # (radial, arc, 3)
    n_arc = ARC_SAMPLES
    index = np.arange(RADIAL_SAMPLES * n_arc).reshape(RADIAL_SAMPLES, n_arc)
    quads = [(index[i, j], index[i, j + 1], index[i + 1, j + 1], index[i + 1, j])
             for i in range(RADIAL_SAMPLES - 1) for j in range(n_arc - 1)]
    triangles = np.array([tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))])
    thickness = np.array(thickness_at).reshape(-1)[triangles].mean(axis=1)
    return grid.reshape(-1, 3), triangles, thickness


def _projected(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3, 2): each face's corners seen from above (x, z)."""
    return vertices[faces][:, :, [0, 2]]


def plateau_coverage(meniscus_vertices: np.ndarray, meniscus_faces: np.ndarray, vertices: np.ndarray,
                     faces: np.ndarray) -> float:
    """The share of the plateau's cartilage area seen from above that lies under the
    meniscus: what MRI studies measure (Bloecker et al. 2011: about 50 % medial, 58 % lateral)."""
    plateau = _projected(vertices, faces)
    edges = plateau[:, 1:] - plateau[:, :1]
    areas = 0.5 * np.abs(edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0])
    centres = plateau.mean(axis=1)
    under = np.zeros(len(centres), dtype=bool)
    for a, b, c in _projected(meniscus_vertices, meniscus_faces):
        v0, v1, v2 = c - a, b - a, centres - a
        d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
        denominator = d00 * d11 - d01 * d01
        if abs(denominator) < 1e-12:
            continue
        d20, d21 = v2 @ v0, v2 @ v1
        u, v = (d11 * d20 - d01 * d21) / denominator, (d00 * d21 - d01 * d20) / denominator
        under |= (u >= 0) & (v >= 0) & (u + v <= 1)
    return float(areas[under].sum() / areas.sum())
