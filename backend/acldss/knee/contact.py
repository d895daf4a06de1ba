"""Elastic-foundation contact of spherical femoral condyles on meshed tibial plateaus.

Each tibial cartilage face carries a spring bed (Bei & Fregly 2004): its depth inside the
condyle's cartilage sphere is ``d = r - |c - s|`` (face centroid c, sphere centre s), the
pressure ``p = K d / h`` (linear) or ``p = -K ln(1 - d/h)`` (nonlinear) with
``K = (1 - nu) E / ((1 + nu)(1 - 2 nu))``, and the face's force ``p A`` acts along the
sphere's normal at the face.  The force field is then the gradient of the stored energy,
so statics and energy checks hold exactly.  Dissipation follows Hunt & Crossley, as in
OpenSim's ElasticFoundationForce: ``p (1 + 1.5 c d')``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .kinematics import LEVI_CIVITA, Pose, cross_sum


def foundation_modulus(youngs_modulus, poisson_ratio):
    nu = poisson_ratio
    return (1.0 - nu) * youngs_modulus / ((1.0 + nu) * (1.0 - 2.0 * nu))


@dataclass(frozen=True)
class ContactSurface:
    centroids: np.ndarray  # (F,3) tibia frame
    areas: np.ndarray  # (F,)
    compartment: np.ndarray  # (F,) index of the condyle each face meets
    sphere_centers: np.ndarray  # (K,3) femur frame
    sphere_radii: np.ndarray  # (K,)
    modulus: float  # K (Pa)
    thickness: float  # h (m)
    nonlinear: bool
    dissipation: float  # c (s/m)

    @cached_property
    def _sums(self) -> np.ndarray:
        """(F, 4K): row f holds [c_f, 1] in its compartment's block, so that one product
        with the face weights gives every compartment's weighted centroid sum and total."""
        k = len(self.sphere_radii)
        out = np.zeros((len(self.areas), 4 * k))
        for j in range(4):
            out[np.arange(len(self.areas)), 4 * self.compartment + j] = (
                self.centroids[:, j] if j < 3 else 1.0)
        return out

    @cached_property
    def _own_sphere(self) -> np.ndarray:
        """Flat index of (face's compartment, face) in a (K, F) array."""
        return self.compartment * len(self.areas) + np.arange(len(self.areas))

    @cached_property
    def _centroid_sq(self) -> np.ndarray:
        return np.einsum("fk,fk->f", self.centroids, self.centroids)

    def pressure(self, depth):
        d = np.maximum(depth, 0.0)
        if self.nonlinear:
            return -self.modulus * np.log1p(-np.minimum(d, 0.999 * self.thickness) / self.thickness)
        return self.modulus * d / self.thickness

    def energy_density(self, depth):
        d = np.maximum(depth, 0.0)
        if self.nonlinear:
            d = np.minimum(d, 0.999 * self.thickness)
            return self.modulus * ((self.thickness - d) * np.log1p(-d / self.thickness) + d)
        return 0.5 * self.modulus * d * d / self.thickness

    def _sphere_centers_in_tibia(self, pose: Pose) -> np.ndarray:
        return (self.sphere_centers[None] - pose.p[:, None, :]) @ pose.R

    def _distances(self, centers: np.ndarray) -> np.ndarray:
        """|c_f - s_k(f)| for every face, by |c|^2 - 2 c.s + |s|^2 (no (B,F,3) temporaries)."""
        b = centers.shape[0]
        dots = np.take((centers @ self.centroids.T).reshape(b, -1), self._own_sphere, axis=1)
        sq = (centers * centers).sum(axis=2)[:, self.compartment]
        return np.sqrt(np.maximum(self._centroid_sq - 2.0 * dots + sq, 1e-30))

    def evaluate(self, pose: Pose, v: np.ndarray | None = None) -> "ContactState":
        """Worked in the tibia frame, where the faces are fixed and only the sphere centres
        move: the net force and moment are then weighted sums over constant centroids."""
        centers = self._sphere_centers_in_tibia(pose)  # (B,K,3)
        dist = self._distances(centers)
        depth = self.sphere_radii[self.compartment] - dist
        pressure = self.pressure(depth)
        if v is not None and self.dissipation:
            lin, omega = pose.twist(v)
            lin_t = (lin[:, None, :] @ pose.R)[:, 0]
            omega_t = (omega[:, None, :] @ pose.R)[:, 0]
            center_vel = -lin_t[:, None, :] - np.einsum("ijk,bj,bpk->bpi", LEVI_CIVITA, omega_t, centers)
            c_dot_v = np.take((center_vel @ self.centroids.T).reshape(len(lin), -1), self._own_sphere, axis=1)
            s_dot_v = np.einsum("bkj,bkj->bk", centers, center_vel)[:, self.compartment]
            depth_rate = (c_dot_v - s_dot_v) / dist
            pressure = pressure * np.maximum(1.0 + 1.5 * self.dissipation * depth_rate, 0.0)
        w = pressure * self.areas / dist
        sums = (w @ self._sums).reshape(-1, len(self.sphere_radii), 4)
        weighted_c, total = sums[:, :, :3], sums[:, :, 3:]
        force_t = (weighted_c - total * centers).sum(axis=1)
        moment_t = cross_sum(centers, weighted_c)
        force = (pose.R @ force_t[:, :, None])[:, :, 0]
        moment = (pose.R @ moment_t[:, :, None])[:, :, 0]
        return ContactState(force, moment, depth, pressure)

    def energy(self, pose: Pose) -> np.ndarray:
        depth = self.sphere_radii[self.compartment] - self._distances(self._sphere_centers_in_tibia(pose))
        return self.energy_density(depth) @ self.areas


@dataclass(frozen=True)
class ContactState:
    force: np.ndarray  # on the tibia (B,3), femur frame
    moment: np.ndarray  # about the tibia origin (B,3)
    depth: np.ndarray  # per face (B,F), negative where apart
    pressure: np.ndarray  # per face (B,F), Pa
