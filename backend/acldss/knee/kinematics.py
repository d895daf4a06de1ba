"""Pose of the tibia in the femur frame, batched over configurations.

Generalised coordinates, in the order of the Pinocchio joint chain:
``q = [anterior, superior, lateral, flexion, adduction, internal_rotation]`` (m, rad).

The tibia frame is placed by translating along the femur's axes (x anterior, y superior,
z lateral for a right knee), then rotating by ``Rz(-flexion) Rx(adduction)
Ry(internal_rotation)``.  The three rotation axes are then exactly Grood & Suntay's
(1983): the femoral medio-lateral axis e1 = -z (positive flexion moves the distal tibia
posteriorly), the floating axis e2, and the tibial long axis e3.  The translations are
along the femur's axes, as in an OpenSim CustomJoint; they equal Grood & Suntay's
translations at zero rotation and differ only to second order in the rotations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COORDINATES = ("anterior", "superior", "lateral", "flexion", "adduction", "internal_rotation")
FLEXION = 3
ROTATION_AXES = ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))

LEVI_CIVITA = np.zeros((3, 3, 3))
LEVI_CIVITA[0, 1, 2] = LEVI_CIVITA[1, 2, 0] = LEVI_CIVITA[2, 0, 1] = 1.0
LEVI_CIVITA[0, 2, 1] = LEVI_CIVITA[2, 1, 0] = LEVI_CIVITA[1, 0, 2] = -1.0


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (B,3) arrays (one einsum: far cheaper than np.cross here)."""
    return np.einsum("ijk,bj,bk->bi", LEVI_CIVITA, a, b)


def cross_matrix(w: np.ndarray) -> np.ndarray:
    """M with a @ M = a x w for row vectors a: crossing with a constant vector as a product."""
    return np.einsum("ijk,k->ji", LEVI_CIVITA, w)


def cross_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum over points of a x b for (B,N,3) arrays: the moment of point forces."""
    return np.einsum("ijk,bpj,bpk->bi", LEVI_CIVITA, a, b)


@dataclass(frozen=True)
class Pose:
    """Batch of tibia poses: origin ``p`` (B,3), rotation ``R`` (B,3,3) and the three
    Grood-Suntay rotation axes as rows of ``axes`` (B,3,3), all in the femur frame."""

    p: np.ndarray
    R: np.ndarray
    axes: np.ndarray

    def to_femur(self, points: np.ndarray) -> np.ndarray:
        """Tibia-frame points (N,3) to femur-frame positions (B,N,3)."""
        return points @ self.R.transpose(0, 2, 1) + self.p[:, None, :]

    def twist(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity of the tibia origin and angular velocity (B,3) for rates ``v`` (B,6)."""
        omega = (v[:, None, 3:] @ self.axes)[:, 0]
        return v[:, :3], omega

    def generalized(self, force: np.ndarray, moment: np.ndarray) -> np.ndarray:
        """Generalised forces (B,6) of a wrench on the tibia: force and moment about its origin."""
        tau = np.empty((force.shape[0], 6))
        tau[:, :3] = force
        tau[:, 3:] = (self.axes @ moment[:, :, None])[:, :, 0]
        return tau


def tibia_pose(q: np.ndarray) -> Pose:
    q = np.atleast_2d(q)
    cos, sin = np.cos(q[:, 3:]).T, np.sin(q[:, 3:]).T
    ct, ca, cr = cos
    st, sa, sr = sin
    b = q.shape[0]
    # R = Rz(-flexion) Rx(adduction) Ry(internal_rotation), written out.
    R = np.empty((b, 3, 3))
    ssa, csa = st * sa, ct * sa
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = ct * cr + ssa * sr, st * ca, ct * sr - ssa * cr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = -st * cr + csa * sr, ct * ca, -st * sr - csa * cr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -ca * sr, sa, ca * cr
    axes = np.zeros((b, 3, 3))
    axes[:, 0, 2] = -1.0
    axes[:, 1, 0], axes[:, 1, 1] = ct, -st
    axes[:, 2] = R[:, :, 1]
    return Pose(q[:, :3].copy(), R, axes)
