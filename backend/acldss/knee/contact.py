"""Elastic-foundation contact of spherical femoral condyles on meshed tibial plateaus.

Each tibial cartilage face carries a spring bed (Bei & Fregly 2004): its depth inside the
condyle's cartilage sphere is ``d = r - |c - s|`` (face centroid c, sphere centre s), the
pressure ``p = K d / h`` (linear) or ``p = -K ln(1 - d/h)`` (nonlinear) with
``K = (1 - nu) E / ((1 + nu)(1 - 2 nu))``, and the face's force ``p A`` acts along the
sphere's normal at the face.  The force field is then the gradient of the stored energy,
so statics and energy checks hold exactly.  Dissipation follows Hunt & Crossley, as in
OpenSim's ElasticFoundationForce: ``p (1 + 1.5 c d')``.

A face enters contact over its first ``ONSET_M`` of depth with a quadratic ramp: the law
reads the depth ``d - ONSET_M / 2`` beyond it and ``d^2 / (2 ONSET_M)`` within it, so the
pressure's slope rises from zero instead of jumping.  Without it a face coming into
contact is a kink in the force field, and where an equilibrium sits on one (a lax knee
with a near-free axial rotation) Newton cycles between the two sides' stiffnesses.  2 um
shifts every pressure by at most 1 um of depth (OpenSim's foundation has no ramp).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit

from .kinematics import Pose

CELLS_PER_SIDE = 6
ONSET_M = 2e-6  # depth over which a face's pressure slope rises from zero (see above)


def foundation_modulus(youngs_modulus, poisson_ratio):
    nu = poisson_ratio
    return (1.0 - nu) * youngs_modulus / ((1.0 + nu) * (1.0 - 2.0 * nu))


class ContactArrays(NamedTuple):
    """What the compiled contact kernels read of a ``ContactSurface``."""

    centroids: np.ndarray  # (F,3) tibia frame, m
    areas: np.ndarray  # (F,) m^2
    compartment: np.ndarray  # (F,) int: the condyle each face meets
    cell_faces: np.ndarray  # faces in cell order
    cell_start: np.ndarray  # (C+1,) int: each cell's first entry in cell_faces
    cell_center: np.ndarray  # (C,3) the cell's bounding sphere, tibia frame
    cell_radius: np.ndarray  # (C,)
    cell_compartment: np.ndarray  # (C,) int
    sphere_centers: np.ndarray  # (K,3) condyle centres, femur frame
    radii: np.ndarray  # (K,) m
    modulus: np.ndarray  # (F,) Pa: each face's foundation modulus
    thickness: np.ndarray  # (F,) m
    nonlinear: bool
    dissipation: float  # s/m


@dataclass(frozen=True)
class ContactSurface:
    centroids: np.ndarray  # (F,3) tibia frame
    areas: np.ndarray  # (F,)
    compartment: np.ndarray  # (F,) index of the condyle each face meets
    sphere_centers: np.ndarray  # (K,3) femur frame
    sphere_radii: np.ndarray  # (K,)
    modulus: float  # K (Pa) of the cartilage
    thickness: float  # h (m) of the cartilage
    nonlinear: bool
    dissipation: float  # c (s/m)
    face_modulus: np.ndarray  # (F,) K of each face's foundation: the cartilage's, or a meniscus'
    face_thickness: np.ndarray  # (F,) h of each face's foundation
    meniscal: np.ndarray  # (F,) bool: the face is a meniscal horn's (whose modulus a calibration fits)

    @cached_property
    def arrays(self) -> ContactArrays:
        """What the compiled kernels read."""
        return ContactArrays(self.centroids, self.areas, self.compartment.astype(np.int64), *self._cells(),
                             self.sphere_centers, self.sphere_radii, self.face_modulus, self.face_thickness,
                             bool(self.nonlinear), float(self.dissipation))

    def _cells(self, per_side: int = CELLS_PER_SIDE):
        """Faces grouped into a per_side x per_side grid per compartment (in the plateau's
        x-z plane), each cell with a sphere bounding its face centroids: a cell whose
        bounding sphere lies outside the condyle's sphere holds no face in contact."""
        groups = []
        for k in range(len(self.sphere_radii)):
            faces = np.flatnonzero(self.compartment == k)
            xz = self.centroids[faces][:, [0, 2]]
            low, high = xz.min(axis=0), xz.max(axis=0)
            cell = np.minimum(((xz - low) / np.maximum(high - low, 1e-12) * per_side).astype(int), per_side - 1)
            key = cell[:, 0] * per_side + cell[:, 1]
            groups += [(k, faces[key == c]) for c in range(per_side * per_side) if np.any(key == c)]
        order = np.concatenate([faces for _, faces in groups])
        start = np.cumsum([0] + [len(faces) for _, faces in groups])
        center = np.array([self.centroids[faces].mean(axis=0) for _, faces in groups])
        radius = np.array([np.linalg.norm(self.centroids[faces] - c, axis=1).max()
                           for (_, faces), c in zip(groups, center, strict=True)])
        return order, start, center, radius, np.array([k for k, _ in groups], dtype=np.int64)

    def energy_density(self, depth):
        """The work of a face's pressure from first touch to ``depth`` (J/m^2): over the
        onset ramp K d^3 / (6 ONSET_M h) (for the nonlinear law its first order: the ramp
        holds a few millionths of a loaded face's energy), then the law's own energy at
        the shifted depth.
        (The nonlinear law's saturation beyond 0.999 h is left out: no knee gets there.)"""
        d = np.maximum(depth, 0.0)
        k, h = self.face_modulus, self.face_thickness
        ramp = k * np.minimum(d, ONSET_M) ** 3 / (6.0 * ONSET_M * h)
        shifted, start = np.maximum(d - 0.5 * ONSET_M, 0.5 * ONSET_M), 0.5 * ONSET_M
        if self.nonlinear:
            shifted = np.minimum(shifted, 0.999 * h)
            law = k * ((h - shifted) * np.log1p(-shifted / h) + shifted - (h - start) * np.log1p(-start / h) - start)
        else:
            law = 0.5 * k * (shifted * shifted - start * start) / h
        return ramp + law

    def evaluate(self, pose: Pose, v: np.ndarray | None = None) -> ContactState:
        """Contact on a batch of poses (for tests and readouts; the solvers call the kernel)."""
        b = pose.p.shape[0]
        moving = v is not None
        v = np.zeros((b, 6)) if v is None else np.atleast_2d(v)
        return ContactState(*_contact_batch(pose.R, pose.p, pose.axes, v, moving, True, self.arrays))

    def energy(self, depth: np.ndarray) -> np.ndarray:
        """Stored energy (J) for per-face depths (B,F)."""
        return self.energy_density(depth) @ self.areas


@dataclass(frozen=True)
class ContactState:
    force: np.ndarray  # on the tibia (B,3), femur frame
    moment: np.ndarray  # about the tibia origin (B,3)
    depth: np.ndarray  # per face (B,F), negative where apart
    pressure: np.ndarray  # per face (B,F), Pa


@njit(cache=True)
def face_pressure(depth, modulus, thickness, nonlinear):
    if depth <= 0.0:
        return 0.0
    d = _law_depth(depth)
    if nonlinear:
        return -modulus * np.log1p(-min(d, 0.999 * thickness) / thickness)
    return modulus * d / thickness


@njit(cache=True)
def _law_depth(depth):
    """The depth the pressure law reads: the onset ramp's, then the depth less half of it."""
    if depth < ONSET_M:
        return 0.5 * depth * depth / ONSET_M
    return depth - 0.5 * ONSET_M


@njit(cache=True)
def _clear_of(cell_center, cell_radius, sphere_center, sphere_radius):
    """Whether a cell's bounding sphere lies outside the condyle's: none of its faces touch."""
    gx, gy, gz = cell_center[0] - sphere_center[0], cell_center[1] - sphere_center[1], cell_center[2] - sphere_center[2]
    return np.sqrt(gx * gx + gy * gy + gz * gz) - cell_radius >= sphere_radius


@njit(cache=True)
def _face_gap(centroid, sphere_center, radius):
    """The face centroid's offset from the condyle centre (dx, dy, dz), its distance, and
    the face's depth in the condyle (negative where apart)."""
    dx, dy, dz = centroid[0] - sphere_center[0], centroid[1] - sphere_center[1], centroid[2] - sphere_center[2]
    dist = np.sqrt(dx * dx + dy * dy + dz * dz)
    return dx, dy, dz, dist, radius - dist


@njit(cache=True)
def contact_wrench(R, p, lin, omega, moving, every_face, c, depth, pressure, force, moment):
    """Force and moment (about the tibia origin, femur frame) of all faces on the tibia.
    With ``every_face`` it fills every face's ``depth`` and ``pressure``; without, it skips
    the cells that cannot touch the condyle and leaves their faces' entries unset (the
    solvers need only the wrench).  Worked in the tibia frame, where the faces are fixed
    and only the sphere centres (and their velocities) move.  ``c``: the ``ContactArrays``."""
    centroids, areas, cell_faces, cell_start = c.centroids, c.areas, c.cell_faces, c.cell_start
    cell_center, cell_radius, cell_compartment = c.cell_center, c.cell_radius, c.cell_compartment
    sphere_centers, radii, modulus, thickness = c.sphere_centers, c.radii, c.modulus, c.thickness
    nonlinear, dissipation = c.nonlinear, c.dissipation
    n_k = radii.shape[0]
    centers = np.zeros((n_k, 3))
    center_vel = np.zeros((n_k, 3))
    lin_t, omega_t = np.zeros(3), np.zeros(3)
    for i in range(3):
        for j in range(3):
            lin_t[i] += R[j, i] * lin[j]
            omega_t[i] += R[j, i] * omega[j]
    for k in range(n_k):
        for i in range(3):
            for j in range(3):
                centers[k, i] += R[j, i] * (sphere_centers[k, j] - p[j])
        if moving:
            c = centers[k]
            center_vel[k, 0] = -lin_t[0] - (omega_t[1] * c[2] - omega_t[2] * c[1])
            center_vel[k, 1] = -lin_t[1] - (omega_t[2] * c[0] - omega_t[0] * c[2])
            center_vel[k, 2] = -lin_t[2] - (omega_t[0] * c[1] - omega_t[1] * c[0])
    fx = fy = fz = mx = my = mz = 0.0
    for cell in range(cell_start.shape[0] - 1):
        k = cell_compartment[cell]
        s = centers[k]
        if not every_face and _clear_of(cell_center[cell], cell_radius[cell], centers[k], radii[k]):
            continue
        for index in range(cell_start[cell], cell_start[cell + 1]):
            f = cell_faces[index]
            dx, dy, dz, dist, d = _face_gap(centroids[f], s, radii[k])
            depth[f] = d
            if d <= 0.0:
                pressure[f] = 0.0
                continue
            pr = face_pressure(d, modulus[f], thickness[f], nonlinear)
            if moving and dissipation > 0.0:
                rate = (dx * center_vel[k, 0] + dy * center_vel[k, 1] + dz * center_vel[k, 2]) / dist
                pr *= max(1.0 + 1.5 * dissipation * rate, 0.0)
            pressure[f] = pr
            # the face's force w (c - s) along the sphere's normal, and its moment c x w (c - s) = w s x c
            w = pr * areas[f] / dist
            fx += w * dx
            fy += w * dy
            fz += w * dz
            cx, cy, cz = centroids[f, 0], centroids[f, 1], centroids[f, 2]
            mx += w * (s[1] * cz - s[2] * cy)
            my += w * (s[2] * cx - s[0] * cz)
            mz += w * (s[0] * cy - s[1] * cx)
    for i in range(3):
        force[i] = R[i, 0] * fx + R[i, 1] * fy + R[i, 2] * fz
        moment[i] = R[i, 0] * mx + R[i, 1] * my + R[i, 2] * mz


@njit(cache=True)
def _contact_batch(R, p, axes, v, moving, every_face, c):
    b, n_f = p.shape[0], c.areas.shape[0]
    force, moment = np.zeros((b, 3)), np.zeros((b, 3))
    depth, pressure = np.empty((b, n_f)), np.empty((b, n_f))
    for i in range(b):
        omega = axes[i].T @ v[i, 3:]
        contact_wrench(R[i], p[i], v[i, :3], omega, moving, every_face, c, depth[i], pressure[i], force[i], moment[i])
    return force, moment, depth, pressure


@njit(cache=True)
def face_pressure_slope(depth, modulus, thickness, nonlinear):
    """d(face_pressure)/d(depth) (Pa/m)."""
    if depth <= 0.0:
        return 0.0
    d, rate = _law_depth(depth), min(depth / ONSET_M, 1.0)
    if nonlinear:
        return rate * modulus / (thickness - d) if d < 0.999 * thickness else 0.0
    return rate * modulus / thickness


@njit(cache=True)
def contact_stiffness(R, p, dR, d2R, c, tau, jac):
    """Add the static contact's generalised forces to ``tau`` and their Jacobian to ``jac``.
    The energy depends on the pose only through each condyle centre s = R^T (S - p) in the
    tibia frame, and dV/ds is the force F the faces take (sum of w (c - s)); so
    tau = -(ds/dq)^T F and dtau/dq = -(ds/dq)^T (dF/ds) (ds/dq) - F . d2s/dq2, where
    dF/ds = sum A [(p' + p / dist) n n^T - (p / dist) I] over the faces in contact."""
    centroids, areas, cell_faces, cell_start = c.centroids, c.areas, c.cell_faces, c.cell_start
    cell_center, cell_radius, cell_compartment = c.cell_center, c.cell_radius, c.cell_compartment
    sphere_centers, radii, modulus, thickness, nonlinear = c.sphere_centers, c.radii, c.modulus, c.thickness, c.nonlinear
    n_k = radii.shape[0]
    centers, forces, stiff = np.zeros((n_k, 3)), np.zeros((n_k, 3)), np.zeros((n_k, 3, 3))
    arm = np.empty((n_k, 3))
    for k in range(n_k):
        for j in range(3):
            arm[k, j] = sphere_centers[k, j] - p[j]
        for i in range(3):
            centers[k, i] = R[0, i] * arm[k, 0] + R[1, i] * arm[k, 1] + R[2, i] * arm[k, 2]
    for cell in range(cell_start.shape[0] - 1):
        k = cell_compartment[cell]
        s = centers[k]
        if _clear_of(cell_center[cell], cell_radius[cell], s, radii[k]):
            continue
        for index in range(cell_start[cell], cell_start[cell + 1]):
            f = cell_faces[index]
            dx, dy, dz, dist, d = _face_gap(centroids[f], s, radii[k])
            if d <= 0.0:
                continue
            pr = face_pressure(d, modulus[f], thickness[f], nonlinear)
            across = areas[f] * pr / dist
            along = (areas[f] * face_pressure_slope(d, modulus[f], thickness[f], nonlinear) + across) / (dist * dist)
            forces[k, 0] += across * dx
            forces[k, 1] += across * dy
            forces[k, 2] += across * dz
            g = stiff[k]
            g[0, 0] += along * dx * dx - across
            g[0, 1] += along * dx * dy
            g[0, 2] += along * dx * dz
            g[1, 1] += along * dy * dy - across
            g[1, 2] += along * dy * dz
            g[2, 2] += along * dz * dz - across
    ds, kds, rf = np.empty((3, 6)), np.empty((3, 6)), np.empty(3)
    for k in range(n_k):
        g = stiff[k]
        g[1, 0], g[2, 0], g[2, 1] = g[0, 1], g[0, 2], g[1, 2]
        for i in range(3):
            for c in range(3):
                ds[i, c] = -R[c, i]
            for j in range(3):
                ds[i, 3 + j] = dR[j, 0, i] * arm[k, 0] + dR[j, 1, i] * arm[k, 1] + dR[j, 2, i] * arm[k, 2]
        F = forces[k]
        for i in range(3):
            for a in range(6):
                kds[i, a] = g[i, 0] * ds[0, a] + g[i, 1] * ds[1, a] + g[i, 2] * ds[2, a]
        for a in range(6):
            tau[a] -= ds[0, a] * F[0] + ds[1, a] * F[1] + ds[2, a] * F[2]
            for b in range(6):
                jac[a, b] -= ds[0, a] * kds[0, b] + ds[1, a] * kds[1, b] + ds[2, a] * kds[2, b]
        for j in range(3):
            for c in range(3):  # d2s/dq_c dq_(3+j) . F = -(dR_j F)_c
                rf[c] = dR[j, c, 0] * F[0] + dR[j, c, 1] * F[1] + dR[j, c, 2] * F[2]
                jac[c, 3 + j] += rf[c]
                jac[3 + j, c] += rf[c]
            for m in range(3):
                bent = 0.0
                for i in range(3):
                    bent += arm[k, i] * (d2R[j, m, i, 0] * F[0] + d2R[j, m, i, 1] * F[1] + d2R[j, m, i, 2] * F[2])
                jac[3 + j, 3 + m] -= bent
