"""Tension elements along point paths (ligament bundles and musculotendon units).

Every element is a polyline through points fixed on the femur, on the tibia, or at the
patella (a point that moves with flexion).  All elements of a model share one
``PathSet``: the points in one index space ``[femur | tibia | patella]`` and, per
segment, its start and end point and the element it belongs to.  The compiled kernels
below turn a pose into lengths and rates, and tensions into the wrench on the tibia.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from .kinematics import FLEXION, tibia_pose

FEMUR, TIBIA, PATELLA = "femur", "tibia", "patella"


@dataclass(frozen=True)
class PatellaTrack:
    """Patella position in the femur frame as a function of knee flexion: a circle of
    ``radius`` about ``center`` in the sagittal plane, turning ``ratio`` times as fast."""

    center: np.ndarray
    radius: float
    angle0: float
    ratio: float


@njit(cache=True)
def patella_position(flexion, center, radius, angle0, ratio, pos, dpos):
    """Fill the patella's position and its derivative with respect to flexion."""
    a = angle0 - ratio * flexion
    c, s = radius * np.cos(a), radius * np.sin(a)
    pos[0], pos[1], pos[2] = center[0] + c, center[1] + s, center[2]
    dpos[0], dpos[1], dpos[2] = ratio * s, -ratio * c, 0.0


@dataclass(frozen=True)
class PathSet:
    femur_points: np.ndarray  # (Pf,3)
    tibia_points: np.ndarray  # (Pt,3)
    patella: PatellaTrack
    seg_start: np.ndarray  # (S,) point index of each segment's start
    seg_end: np.ndarray  # (S,)
    owner: np.ndarray  # (S,) element of each segment
    n_elements: int

    @classmethod
    def build(cls, paths: list[list[tuple[str, np.ndarray | None]]], patella: PatellaTrack) -> "PathSet":
        """``paths``: per element, its points in order as (body, point-or-None)."""
        femur, tibia, refs = [], [], []
        for path in paths:
            row = []
            for body, point in path:
                if body == FEMUR:
                    row.append((FEMUR, len(femur)))
                    femur.append(point)
                elif body == TIBIA:
                    row.append((TIBIA, len(tibia)))
                    tibia.append(point)
                else:
                    row.append((PATELLA, 0))
            refs.append(row)
        offset = {FEMUR: 0, TIBIA: len(femur), PATELLA: len(femur) + len(tibia)}
        start, end, owner = [], [], []
        for e, row in enumerate(refs):
            for (ba, ia), (bb, ib) in zip(row[:-1], row[1:]):
                start.append(offset[ba] + ia)
                end.append(offset[bb] + ib)
                owner.append(e)
        return cls(
            femur_points=np.array(femur, dtype=float).reshape(-1, 3),
            tibia_points=np.array(tibia, dtype=float).reshape(-1, 3),
            patella=patella,
            seg_start=np.array(start, dtype=np.int64),
            seg_end=np.array(end, dtype=np.int64),
            owner=np.array(owner, dtype=np.int64),
            n_elements=len(paths),
        )

    @cached_property
    def arrays(self) -> tuple:
        """What the compiled kernels read, in the order ``path_geometry`` takes it."""
        t = self.patella
        return (self.femur_points, self.tibia_points, np.asarray(t.center, dtype=float), float(t.radius),
                float(t.angle0), float(t.ratio), self.seg_start, self.seg_end, self.owner)

    def lengths(self, q: np.ndarray) -> np.ndarray:
        """Element lengths (B,E) at configurations ``q`` (B,6)."""
        q = np.atleast_2d(q)
        pose = tibia_pose(q)
        out = np.zeros((len(q), self.n_elements))
        x, vel, unit, rates = path_scratch(self)
        still = np.zeros(3)
        for i in range(len(q)):
            path_geometry(pose.R[i], pose.p[i], still, still, False, q[i, FLEXION], 0.0, *self.arrays,
                          out[i], rates, x, vel, unit)
        return out


def path_scratch(paths: PathSet) -> tuple:
    """Work arrays for ``path_geometry``: point positions, point velocities, segment units,
    element rates."""
    n_points = len(paths.femur_points) + len(paths.tibia_points) + 1
    return (np.zeros((n_points, 3)), np.zeros((n_points, 3)), np.zeros((len(paths.owner), 3)),
            np.zeros(paths.n_elements))


@njit(cache=True)
def path_geometry(R, p, lin, omega, moving, flexion, flexion_rate, femur_points, tibia_points, pat_center,
                  pat_radius, pat_angle0, pat_ratio, seg_start, seg_end, owner, lengths, rates, x, vel, unit):
    """Fill every point's position ``x`` (and velocity ``vel`` if ``moving``), every
    segment's unit vector, and the elements' ``lengths`` and lengthening ``rates``.
    Returns d(patella position)/d(flexion) for the patella's generalised force."""
    nf, nt = femur_points.shape[0], tibia_points.shape[0]
    for i in range(nf):
        x[i] = femur_points[i]
        vel[i] = 0.0
    for i in range(nt):
        for r in range(3):
            x[nf + i, r] = p[r] + R[r, 0] * tibia_points[i, 0] + R[r, 1] * tibia_points[i, 1] \
                + R[r, 2] * tibia_points[i, 2]
        if moving:
            a = x[nf + i] - p
            vel[nf + i, 0] = lin[0] + omega[1] * a[2] - omega[2] * a[1]
            vel[nf + i, 1] = lin[1] + omega[2] * a[0] - omega[0] * a[2]
            vel[nf + i, 2] = lin[2] + omega[0] * a[1] - omega[1] * a[0]
    dpos = np.empty(3)
    patella_position(flexion, pat_center, pat_radius, pat_angle0, pat_ratio, x[nf + nt], dpos)
    vel[nf + nt] = dpos * flexion_rate
    lengths[:] = 0.0
    rates[:] = 0.0
    for s in range(seg_start.shape[0]):
        d = x[seg_end[s]] - x[seg_start[s]]
        length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        unit[s] = d / length
        lengths[owner[s]] += length
        if moving:
            dv = vel[seg_end[s]] - vel[seg_start[s]]
            rates[owner[s]] += unit[s, 0] * dv[0] + unit[s, 1] * dv[1] + unit[s, 2] * dv[2]
    return dpos


@njit(cache=True)
def path_wrench(p, n_femur, n_tibia, seg_start, seg_end, owner, x, unit, tension, dpos, force, moment):
    """Add to ``force`` and ``moment`` (about the tibia origin) the pull of element tensions
    on the tibia; return the generalised flexion force they exert through the patella."""
    patella = n_femur + n_tibia
    flexion_force = 0.0
    for s in range(seg_start.shape[0]):
        pull = tension[owner[s]] * unit[s]  # on the segment's start point, towards its end
        for point, sign in ((seg_start[s], 1.0), (seg_end[s], -1.0)):
            if n_femur <= point < patella:
                a = x[point] - p
                force += sign * pull
                moment[0] += sign * (a[1] * pull[2] - a[2] * pull[1])
                moment[1] += sign * (a[2] * pull[0] - a[0] * pull[2])
                moment[2] += sign * (a[0] * pull[1] - a[1] * pull[0])
            elif point == patella:
                flexion_force += sign * (pull[0] * dpos[0] + pull[1] * dpos[1] + pull[2] * dpos[2])
    return flexion_force
