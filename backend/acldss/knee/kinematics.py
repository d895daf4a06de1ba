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


@njit(cache=True)
def _factor(kind, angle, order, out):
    """The ``order``-th derivative of one factor of R: Rz(-angle) (kind 0), Rx (1), Ry (2)."""
    c, s = np.cos(angle), np.sin(angle)
    for _ in range(order):  # d/dangle of (c, s) is (-s, c)
        c, s = -s, c
    rigid = 1.0 if order == 0 else 0.0
    out[:] = 0.0
    if kind == 0:
        out[0, 0], out[0, 1], out[1, 0], out[1, 1], out[2, 2] = c, s, -s, c, rigid
    elif kind == 1:
        out[0, 0], out[1, 1], out[1, 2], out[2, 1], out[2, 2] = rigid, c, -s, s, c
    else:
        out[0, 0], out[0, 2], out[1, 1], out[2, 0], out[2, 2] = c, s, rigid, -s, c


@njit(cache=True)
def rotation_derivatives(q, dR, d2R):
    """Fill dR[j] = dR/dq[3 + j] and d2R[j, k] = d2R/dq[3 + j]dq[3 + k] (each 3x3): the
    product Rz(-flexion) Rx(adduction) Ry(internal_rotation) with its factors differentiated."""
    f = np.empty((3, 3, 3, 3))  # factor, derivative order, 3x3
    for kind in range(3):
        for order in range(3):
            _factor(kind, q[3 + kind], order, f[kind, order])
    for j in range(3):
        _product(f[0, int(j == 0)], f[1, int(j == 1)], f[2, int(j == 2)], dR[j])
        for k in range(3):
            _product(f[0, int(j == 0) + int(k == 0)], f[1, int(j == 1) + int(k == 1)], f[2, int(j == 2) + int(k == 2)],
                     d2R[j, k])


@njit(cache=True)
def _product(a, b, c, out):
    """out = a b c for 3x3 matrices, written out (a BLAS call per product costs more)."""
    for i in range(3):
        for j in range(3):
            total = 0.0
            for m in range(3):
                ab = a[i, 0] * b[0, m] + a[i, 1] * b[1, m] + a[i, 2] * b[2, m]
                total += ab * c[m, j]
            out[i, j] = total


@njit(cache=True)
def point_jacobian(dR, a, J):
    """Fill J (3x6) = dx/dq of the femur-frame position x = p + R a of the tibial point ``a``."""
    J[:] = 0.0
    for r in range(3):
        J[r, r] = 1.0
        for j in range(3):
            J[r, 3 + j] = dR[j, r, 0] * a[0] + dR[j, r, 1] * a[1] + dR[j, r, 2] * a[2]


@njit(cache=True)
def add_point_curvature(d2R, a, vec, scale, H):
    """Add ``scale`` times vec . d2x/dq2 of the tibial point ``a`` to H (6x6): only the
    rotations bend a point's path."""
    for j in range(3):
        for k in range(3):
            total = 0.0
            for r in range(3):
                total += vec[r] * (d2R[j, k, r, 0] * a[0] + d2R[j, k, r, 1] * a[1] + d2R[j, k, r, 2] * a[2])
            H[3 + j, 3 + k] += scale * total
