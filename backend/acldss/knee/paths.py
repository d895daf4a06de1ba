"""Tension elements along point paths (ligament bundles and musculotendon units).

Every element is a polyline through points fixed on the femur, on the tibia, or at the
patella (a point that moves with flexion).  All elements of a model share one
``PathSet`` so that lengths, rates and the resulting wrench on the tibia are computed
with a handful of array operations for all of them at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import FLEXION, LEVI_CIVITA, Pose, cross_sum

FEMUR, TIBIA, PATELLA = "femur", "tibia", "patella"


@dataclass(frozen=True)
class PatellaTrack:
    """Patella position in the femur frame as a function of knee flexion."""

    center: np.ndarray
    radius: float
    angle0: float
    ratio: float

    def position(self, flexion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (B,3) and its derivative with respect to flexion (B,3)."""
        a = self.angle0 - self.ratio * flexion
        c, s = self.radius * np.cos(a), self.radius * np.sin(a)
        pos = np.empty((len(a), 3))
        pos[:, 0], pos[:, 1], pos[:, 2] = c, s, 0.0
        pos += self.center
        dpos = np.zeros((len(a), 3))
        dpos[:, 0], dpos[:, 1] = self.ratio * s, -self.ratio * c
        return pos, dpos


@dataclass(frozen=True)
class PathSet:
    femur_points: np.ndarray  # (Pf,3)
    tibia_points: np.ndarray  # (Pt,3)
    patella: PatellaTrack
    seg_vector: np.ndarray  # (S,P), P = [femur | tibia | patella] points: end minus start of each segment
    incidence: np.ndarray  # (E,S): 1 where segment s belongs to element e
    tibia_action: np.ndarray  # (Pt,S): +1 if the tibia point is a segment's start, -1 its end
    patella_action: np.ndarray  # (S,)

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
        nf, nt = len(femur), len(tibia)
        offset = {FEMUR: 0, TIBIA: nf, PATELLA: nf + nt}
        seg_a, seg_b, owner = [], [], []
        for e, row in enumerate(refs):
            for (ba, ia), (bb, ib) in zip(row[:-1], row[1:]):
                seg_a.append(offset[ba] + ia)
                seg_b.append(offset[bb] + ib)
                owner.append(e)
        n_seg = len(seg_a)
        incidence = np.zeros((len(paths), n_seg))
        incidence[owner, np.arange(n_seg)] = 1.0
        action = np.zeros((nf + nt + 1, n_seg))
        action[seg_a, np.arange(n_seg)] += 1.0
        action[seg_b, np.arange(n_seg)] -= 1.0
        return cls(
            femur_points=np.array(femur, dtype=float).reshape(-1, 3),
            tibia_points=np.array(tibia, dtype=float).reshape(-1, 3),
            patella=patella,
            seg_vector=-action.T,
            incidence=incidence,
            tibia_action=action[nf : nf + nt],
            patella_action=action[nf + nt],
        )

    def evaluate(self, pose: Pose, q: np.ndarray, v: np.ndarray | None = None) -> "PathState":
        b = q.shape[0]
        nf, nt = len(self.femur_points), len(self.tibia_points)
        x = np.empty((b, nf + nt + 1, 3))
        x[:, :nf] = self.femur_points
        x[:, nf : nf + nt] = pose.to_femur(self.tibia_points)
        pat, dpat = self.patella.position(q[:, FLEXION])
        x[:, -1] = pat
        d = self.seg_vector @ x
        seg_len = np.sqrt(np.einsum("bsk,bsk->bs", d, d))
        unit = d / seg_len[:, :, None]
        lengths = seg_len @ self.incidence.T
        rates = None
        if v is not None:
            vel = np.zeros_like(x)
            lin, omega = pose.twist(v)
            arm = x[:, nf : nf + nt] - pose.p[:, None, :]
            vel[:, nf : nf + nt] = lin[:, None, :] + np.einsum("ijk,bj,bpk->bpi", LEVI_CIVITA, omega, arm)
            vel[:, -1] = dpat * v[:, FLEXION, None]
            seg_rate = np.einsum("bsk,bsk->bs", unit, self.seg_vector @ vel)
            rates = seg_rate @ self.incidence.T
        return PathState(x[:, nf : nf + nt], dpat, unit, lengths, rates)

    def wrench(self, pose: Pose, state: "PathState", tension: np.ndarray):
        """Force and moment (about its origin) on the tibia of element tensions (B,E) pulling
        along their paths, and the generalised flexion force they exert through the patella."""
        pull = (tension @ self.incidence)[:, :, None] * state.unit  # force on each segment's start point
        on_tibia = self.tibia_action @ pull
        force = on_tibia.sum(axis=1)
        moment = cross_sum(state.tibia_x - pose.p[:, None, :], on_tibia)
        on_patella = self.patella_action @ pull
        return force, moment, (on_patella * state.patella_dpos).sum(axis=1)


@dataclass(frozen=True)
class PathState:
    tibia_x: np.ndarray  # tibia path points in the femur frame (B,Pt,3)
    patella_dpos: np.ndarray  # d(patella position)/d(flexion) (B,3)
    unit: np.ndarray  # segment unit vectors (B,S,3)
    lengths: np.ndarray  # element lengths (B,E)
    rates: np.ndarray | None  # element lengthening speeds (B,E)
