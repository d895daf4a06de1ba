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
from numba import njit

COORDINATES = ("anterior", "superior", "lateral", "flexion", "adduction", "internal_rotation")
FLEXION = 3
ROTATION_AXES = ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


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


@njit(cache=True)
def frame(q, R, axes):
    """Fill the rotation ``R`` and the Grood-Suntay axes (rows of ``axes``) of one pose ``q``."""
    ct, st = np.cos(q[3]), np.sin(q[3])
    ca, sa = np.cos(q[4]), np.sin(q[4])
    cr, sr = np.cos(q[5]), np.sin(q[5])
    # R = Rz(-flexion) Rx(adduction) Ry(internal_rotation), written out.
    R[0, 0], R[0, 1], R[0, 2] = ct * cr + st * sa * sr, st * ca, ct * sr - st * sa * cr
    R[1, 0], R[1, 1], R[1, 2] = -st * cr + ct * sa * sr, ct * ca, -st * sr - ct * sa * cr
    R[2, 0], R[2, 1], R[2, 2] = -ca * sr, sa, ca * cr
    axes[0, 0], axes[0, 1], axes[0, 2] = 0.0, 0.0, -1.0
    axes[1, 0], axes[1, 1], axes[1, 2] = ct, -st, 0.0
    axes[2, 0], axes[2, 1], axes[2, 2] = R[0, 1], R[1, 1], R[2, 1]


@njit(cache=True)
def _frames(q):
    b = q.shape[0]
    R, axes = np.empty((b, 3, 3)), np.empty((b, 3, 3))
    for i in range(b):
        frame(q[i], R[i], axes[i])
    return R, axes


def tibia_pose(q: np.ndarray) -> Pose:
    q = np.atleast_2d(np.asarray(q, dtype=float))
    R, axes = _frames(q)
    return Pose(q[:, :3].copy(), R, axes)
