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
from typing import NamedTuple

import numpy as np
from numba import njit

from .kinematics import FLEXION, add_point_curvature, point_jacobian, tibia_pose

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
class Wrap:
    """A frictionless cylinder fixed to the femur, its axis along the femur's z, over which
    an element's femur-to-tibia segment wraps where the straight line would cross it.
    ``sense`` +1: the path from the femoral to the tibial point turns about +z (passes
    posterior of the axis going distally); -1 the other way."""

    center: np.ndarray  # (3,) femur frame, m (z only places it for display and OpenSim)
    radius: float  # m
    sense: float


class PathArrays(NamedTuple):
    """What the compiled path kernels read of a ``PathSet`` (femur frame, m)."""

    femur_points: np.ndarray  # (Pf,3) fixed points, femur frame
    tibia_points: np.ndarray  # (Pt,3) tibia frame
    pat_center: np.ndarray  # (3,) the patella track's centre, femur frame
    pat_radius: float
    pat_angle0: float  # rad
    pat_ratio: float  # patella turn per unit flexion
    seg_start: np.ndarray  # (S,) int: a segment's start in the point space [femur | tibia | patella]
    seg_end: np.ndarray  # (S,) int
    owner: np.ndarray  # (S,) int: the element a segment belongs to
    seg_wrap: np.ndarray  # (S,) int: index into the wraps, -1 straight
    wrap_center: np.ndarray  # (W,3) femur frame
    wrap_radius: np.ndarray  # (W,)
    wrap_sense: np.ndarray  # (W,) +1 / -1


@dataclass(frozen=True)
class PathSet:
    femur_points: np.ndarray  # (Pf,3)
    tibia_points: np.ndarray  # (Pt,3)
    patella: PatellaTrack
    seg_start: np.ndarray  # (S,) point index of each segment's start
    seg_end: np.ndarray  # (S,)
    owner: np.ndarray  # (S,) element of each segment
    n_elements: int
    seg_wrap: np.ndarray  # (S,) index into the wraps, -1 for a straight segment
    wraps: tuple[Wrap, ...]

    @classmethod
    def build(cls, paths: list[list[tuple[str, np.ndarray | None]]], patella: PatellaTrack,
              wraps: list[Wrap | None] | None = None) -> PathSet:
        """``paths``: per element, its points in order as (body, point-or-None); ``wraps``:
        per element, the cylinder its femur-to-tibia segment wraps over, or None."""
        wraps = wraps or [None] * len(paths)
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
        start, end, owner, seg_wrap, used = [], [], [], [], []
        for e, row in enumerate(refs):
            for (ba, ia), (bb, ib) in zip(row[:-1], row[1:], strict=True):
                start.append(offset[ba] + ia)
                end.append(offset[bb] + ib)
                owner.append(e)
                wrapped = wraps[e] is not None and {ba, bb} == {FEMUR, TIBIA}
                seg_wrap.append(len(used) if wrapped else -1)
                if wrapped:
                    used.append(wraps[e])
        return cls(
            femur_points=np.array(femur, dtype=float).reshape(-1, 3),
            tibia_points=np.array(tibia, dtype=float).reshape(-1, 3),
            patella=patella,
            seg_start=np.array(start, dtype=np.int64),
            seg_end=np.array(end, dtype=np.int64),
            owner=np.array(owner, dtype=np.int64),
            n_elements=len(paths),
            seg_wrap=np.array(seg_wrap, dtype=np.int64),
            wraps=tuple(used),
        )

    @cached_property
    def arrays(self) -> PathArrays:
        """What the compiled kernels read."""
        t = self.patella
        centers = np.array([w.center for w in self.wraps], dtype=float).reshape(-1, 3)
        radii = np.array([w.radius for w in self.wraps], dtype=float)
        senses = np.array([w.sense for w in self.wraps], dtype=float)
        return PathArrays(self.femur_points, self.tibia_points, np.asarray(t.center, dtype=float), float(t.radius),
                          float(t.angle0), float(t.ratio), self.seg_start, self.seg_end, self.owner, self.seg_wrap,
                          centers, radii, senses)

    def lengths(self, q: np.ndarray) -> np.ndarray:
        """Element lengths (B,E) at configurations ``q`` (B,6)."""
        q = np.atleast_2d(q)
        pose = tibia_pose(q)
        out = np.zeros((len(q), self.n_elements))
        x, vel, unit, rates = path_scratch(self)
        still = np.zeros(3)
        for i in range(len(q)):
            path_geometry(pose.R[i], pose.p[i], still, still, False, q[i, FLEXION], 0.0, self.arrays,
                          out[i], rates, x, vel, unit)
        return out


def path_scratch(paths: PathSet) -> tuple:
    """Work arrays for ``path_geometry``: point positions, point velocities, segment units,
    element rates."""
    n_points = len(paths.femur_points) + len(paths.tibia_points) + 1
    return (np.zeros((n_points, 3)), np.zeros((n_points, 3)), np.zeros((len(paths.owner), 3)),
            np.zeros(paths.n_elements))


@njit(cache=True)
def patella_curvature(flexion, radius, angle0, ratio, out):
    """Fill d2(patella position)/d(flexion)2."""
    a = angle0 - ratio * flexion
    out[0], out[1], out[2] = -ratio * ratio * radius * np.cos(a), -ratio * ratio * radius * np.sin(a), 0.0


@njit(cache=True)
def wrapped_segment(femoral, tibial, center, radius, sense, grad, hess):
    """Length of the shortest path from ``femoral`` to ``tibial`` that keeps outside a
    cylinder (axis along z through ``center``) on the side ``sense`` says, and in ``grad``
    and ``hess`` its gradient and Hessian with respect to the tibial point.  In the
    cylinder's cross-section the path is tangent, arc, tangent; unrolled, the whole path
    is a straight line, so its length is the hypotenuse of that planar length and the
    axial separation.  Where the straight line clears the cylinder (the tangent points
    would cross) it is the straight line, which the wrapped length meets with the same
    slope.  The planar length's gradient is the unit tangent u at the tibial end and its
    Hessian (I - u u^T) / l_s, l_s the tangent's length: the tangent turns about its
    point on the cylinder as the tibial point moves across it."""
    px, py = femoral[0] - center[0], femoral[1] - center[1]
    sx, sy = tibial[0] - center[0], tibial[1] - center[1]
    dz = tibial[2] - femoral[2]
    dp, ds = np.sqrt(px * px + py * py), np.sqrt(sx * sx + sy * sy)
    if dp > radius and ds > radius:
        t1 = np.arctan2(py, px) + sense * np.arccos(radius / dp)
        t2 = np.arctan2(sy, sx) - sense * np.arccos(radius / ds)
        arc = sense * (t2 - t1)
        arc = (arc + np.pi) % (2.0 * np.pi) - np.pi
        if arc > 0.0:
            lp, ls = np.sqrt(dp * dp - radius * radius), np.sqrt(ds * ds - radius * radius)
            planar = lp + radius * arc + ls
            length = np.sqrt(planar * planar + dz * dz)
            ux = (sx - radius * np.cos(t2)) / ls
            uy = (sy - radius * np.sin(t2)) / ls
            grad[0], grad[1], grad[2] = planar / length * ux, planar / length * uy, dz / length
            # d2L = (a a^T + P d2P + e_z e_z^T - grad grad^T) / L, a = (u, 0), P the planar length
            a = (ux, uy, 0.0)
            for i in range(3):
                for j in range(3):
                    hess[i, j] = a[i] * a[j] - grad[i] * grad[j]
            hess[2, 2] += 1.0
            turn = planar / ls
            hess[0, 0] += turn * (1.0 - ux * ux)
            hess[0, 1] -= turn * ux * uy
            hess[1, 0] -= turn * ux * uy
            hess[1, 1] += turn * (1.0 - uy * uy)
            for i in range(3):
                for j in range(3):
                    hess[i, j] /= length
            return length
    d = (tibial[0] - femoral[0], tibial[1] - femoral[1], dz)
    length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    for i in range(3):
        grad[i] = d[i] / length
    for i in range(3):
        for j in range(3):
            hess[i, j] = ((1.0 if i == j else 0.0) - grad[i] * grad[j]) / length
    return length


@njit(cache=True)
def path_geometry(R, p, lin, omega, moving, flexion, flexion_rate, g, lengths, rates, x, vel, unit):
    """Fill every point's position ``x`` (and velocity ``vel`` if ``moving``), every
    segment's unit vector, and the elements' ``lengths`` and lengthening ``rates``.
    Returns d(patella position)/d(flexion) for the patella's generalised force.  A wrapped
    segment's "unit vector" is the gradient of its length with respect to its end point
    (minus that of its start point when the start is the tibial one), so the pull and the
    rate use it as they use a straight segment's direction.  ``g``: the ``PathArrays``."""
    femur_points, tibia_points = g.femur_points, g.tibia_points
    seg_start, seg_end, owner, seg_wrap = g.seg_start, g.seg_end, g.owner, g.seg_wrap
    nf, nt = femur_points.shape[0], tibia_points.shape[0]
    for i in range(nf):
        x[i] = femur_points[i]
        vel[i] = 0.0
    for i in range(nt):
        for r in range(3):
            x[nf + i, r] = p[r] + R[r, 0] * tibia_points[i, 0] + R[r, 1] * tibia_points[i, 1] \
                + R[r, 2] * tibia_points[i, 2]
        if moving:
            a0, a1, a2 = x[nf + i, 0] - p[0], x[nf + i, 1] - p[1], x[nf + i, 2] - p[2]
            vel[nf + i, 0] = lin[0] + omega[1] * a2 - omega[2] * a1
            vel[nf + i, 1] = lin[1] + omega[2] * a0 - omega[0] * a2
            vel[nf + i, 2] = lin[2] + omega[0] * a1 - omega[1] * a0
    dpos = np.empty(3)
    patella_position(flexion, g.pat_center, g.pat_radius, g.pat_angle0, g.pat_ratio, x[nf + nt], dpos)
    for r in range(3):
        vel[nf + nt, r] = dpos[r] * flexion_rate
    lengths[:] = 0.0
    rates[:] = 0.0
    grad, hess = np.empty(3), np.empty((3, 3))
    for s in range(seg_start.shape[0]):
        w = seg_wrap[s]
        start, end = seg_start[s], seg_end[s]
        if w >= 0:
            tibia_first = start >= nf
            a, b = (end, start) if tibia_first else (start, end)
            length = wrapped_segment(x[a], x[b], g.wrap_center[w], g.wrap_radius[w], g.wrap_sense[w], grad, hess)
            sign = -1.0 if tibia_first else 1.0
            for r in range(3):
                unit[s, r] = sign * grad[r]
        else:
            d0, d1, d2 = x[end, 0] - x[start, 0], x[end, 1] - x[start, 1], x[end, 2] - x[start, 2]
            length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            unit[s, 0], unit[s, 1], unit[s, 2] = d0 / length, d1 / length, d2 / length
        lengths[owner[s]] += length
        if moving:
            rates[owner[s]] += (unit[s, 0] * (vel[end, 0] - vel[start, 0]) + unit[s, 1] * (vel[end, 1] - vel[start, 1])
                                + unit[s, 2] * (vel[end, 2] - vel[start, 2]))
    return dpos


@njit(cache=True)
def add_force_at(a0, a1, a2, f0, f1, f2, force, moment):
    """Add the force (f0, f1, f2), applied at the arm (a0, a1, a2) from the tibia origin, to
    ``force`` and to ``moment`` about that origin."""
    force[0] += f0
    force[1] += f1
    force[2] += f2
    moment[0] += a1 * f2 - a2 * f1
    moment[1] += a2 * f0 - a0 * f2
    moment[2] += a0 * f1 - a1 * f0


@njit(cache=True)
def path_wrench(p, g, x, unit, tension, dpos, force, moment):
    """Add to ``force`` and ``moment`` (about the tibia origin) the pull of element tensions
    on the tibia; return the generalised flexion force they exert through the patella."""
    seg_start, seg_end, owner = g.seg_start, g.seg_end, g.owner
    n_femur = g.femur_points.shape[0]
    patella = n_femur + g.tibia_points.shape[0]
    flexion_force = 0.0
    for s in range(seg_start.shape[0]):
        t = tension[owner[s]]  # pulls the segment's start point towards its end, the end back
        u0, u1, u2 = t * unit[s, 0], t * unit[s, 1], t * unit[s, 2]
        for point, sign in ((seg_start[s], 1.0), (seg_end[s], -1.0)):
            f0, f1, f2 = sign * u0, sign * u1, sign * u2
            if n_femur <= point < patella:
                add_force_at(x[point, 0] - p[0], x[point, 1] - p[1], x[point, 2] - p[2], f0, f1, f2, force, moment)
            elif point == patella:
                flexion_force += f0 * dpos[0] + f1 * dpos[1] + f2 * dpos[2]
    return flexion_force


@njit(cache=True)
def _end_jacobian(point, n_femur, patella, tibia_points, dR, dpos, J):
    """dx/dq (3x6) of one path point: nothing for the femur's, the tibia's rigid motion, the
    patella's track in flexion."""
    if n_femur <= point < patella:
        point_jacobian(dR, tibia_points[point - n_femur], J)
        return
    J[:] = 0.0
    if point == patella:
        for r in range(3):
            J[r, FLEXION] = dpos[r]


@njit(cache=True)
def _add_end_curvature(point, n_femur, patella, tibia_points, d2R, d2pos, vec, scale, H):
    """Add ``scale`` times vec . d2x/dq2 of one path point to H."""
    if n_femur <= point < patella:
        add_point_curvature(d2R, tibia_points[point - n_femur], vec, scale, H)
    elif point == patella:
        H[FLEXION, FLEXION] += scale * (vec[0] * d2pos[0] + vec[1] * d2pos[1] + vec[2] * d2pos[2])


@njit(cache=True)
def path_stiffness(dR, d2R, dpos, d2pos, g, x, unit, tension, slope, gradient, jac):
    """Fill ``gradient[e]`` = dL_e/dq (6,) of every element that pulls or is about to (a
    slack one, with no tension and no ``slope`` dt/dL, exerts nothing: its row stays zero)
    and add -t_e d2L_e/dq2 to ``jac`` (the caller adds the rest of d(-t_e dL_e/dq)/dq,
    -dt_e/dL_e g_e g_e^T).  After
    ``path_geometry`` at the same pose (static: its ``x`` and ``unit``).  A straight
    segment's length Hessian in its end points is (I - u u^T) / l on the difference of
    their motions; a wrapped one's comes from ``wrapped_segment``."""
    tibia_points, seg_start, seg_end, owner, seg_wrap = g.tibia_points, g.seg_start, g.seg_end, g.owner, g.seg_wrap
    n_femur = g.femur_points.shape[0]
    patella = n_femur + tibia_points.shape[0]
    ja, jb, d, hd = np.empty((3, 6)), np.empty((3, 6)), np.empty((3, 6)), np.empty((3, 6))
    grad, hess, u = np.empty(3), np.empty((3, 3)), np.empty(3)
    gradient[:] = 0.0
    for s in range(seg_start.shape[0]):
        e, t = owner[s], tension[owner[s]]
        if t == 0.0 and slope[e] == 0.0:
            continue
        start, end = seg_start[s], seg_end[s]
        _end_jacobian(start, n_femur, patella, tibia_points, dR, dpos, ja)
        _end_jacobian(end, n_femur, patella, tibia_points, dR, dpos, jb)
        w = seg_wrap[s]
        if w >= 0:  # one end on the femur, fixed: the other's motion alone
            tibial, femoral = (start, end) if start >= n_femur else (end, start)
            wrapped_segment(x[femoral], x[tibial], g.wrap_center[w], g.wrap_radius[w], g.wrap_sense[w], grad, hess)
            for r in range(3):
                for c in range(6):
                    d[r, c] = ja[r, c] + jb[r, c]  # the femoral end's rows are zero
            _add_end_curvature(tibial, n_femur, patella, tibia_points, d2R, d2pos, grad, -t, jac)
        else:
            length = 0.0
            for r in range(3):
                u[r] = unit[s, r]
                length += (x[end, r] - x[start, r]) * u[r]
            for r in range(3):
                grad[r] = u[r]
                for c in range(3):
                    hess[r, c] = ((1.0 if r == c else 0.0) - u[r] * u[c]) / length
                for c in range(6):
                    d[r, c] = jb[r, c] - ja[r, c]
            _add_end_curvature(end, n_femur, patella, tibia_points, d2R, d2pos, u, -t, jac)
            _add_end_curvature(start, n_femur, patella, tibia_points, d2R, d2pos, u, t, jac)
        for a in range(6):
            gradient[e, a] += d[0, a] * grad[0] + d[1, a] * grad[1] + d[2, a] * grad[2]
        if t != 0.0:
            for r in range(3):
                for a in range(6):
                    hd[r, a] = hess[r, 0] * d[0, a] + hess[r, 1] * d[1, a] + hess[r, 2] * d[2, a]
            for a in range(6):
                for b in range(6):
                    jac[a, b] -= t * (d[0, a] * hd[0, b] + d[1, a] * hd[1, b] + d[2, a] * hd[2, b])
