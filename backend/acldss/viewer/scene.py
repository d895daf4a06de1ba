"""What the viewer draws, computed from a plan result alone: poses from the stored
flexion sweeps, ligament segments and their colours, the tibial tunnel sites."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ..knee.kinematics import COORDINATES, tibia_pose
from ..knee.model import KneeModel, compile_model
from ..knee.schema import loads_spec
from ..planning.conventions import tunnel_point
from ..planning.graft import graft_bundles
from ..planning.result import CandidateResult, Curves, PlanResult
from ..protocols.readout import CLINICAL_NAMES, MIRRORED

MM = 1e-3
SLACK_RGB = (150, 150, 150)
# strain -> colour: slack grey, then green (taut) through yellow to red at 8 % and above
SCALE_STOPS = ((0.0, (40, 170, 60)), (0.04, (240, 200, 30)), (0.08, (210, 30, 30)))
SCALE_MAX = SCALE_STOPS[-1][0]


def strain_rgb(strain: float) -> tuple[int, int, int]:
    if strain <= 0.0:
        return SLACK_RGB
    for (s0, c0), (s1, c1) in zip(SCALE_STOPS, SCALE_STOPS[1:], strict=False):
        if strain <= s1:
            t = (strain - s0) / (s1 - s0)
            return tuple(int(round(a + t * (b - a))) for a, b in zip(c0, c1, strict=True))
    return SCALE_STOPS[-1][1]


def rank_rgb(rank: int, count: int) -> tuple[int, int, int]:
    """Best rank blue, worst orange."""
    t = 0.0 if count <= 1 else (rank - 1) / (count - 1)
    return (int(30 + 210 * t), int(120 + 20 * t), int(230 - 200 * t))


def _engine_q(clinical, side: str) -> np.ndarray:
    """The engine's coordinates from clinical ones (``clinical(name)`` -> mm or deg)."""
    q = np.empty(6)
    for i, name in enumerate(COORDINATES):
        value = float(clinical(CLINICAL_NAMES[name]))
        if side == "left" and name in MIRRORED:
            value = -value
        q[i] = value * MM if i < 3 else np.radians(value)
    return q


def _q(curves: Curves, flexion_deg: float, side: str, force_n: float = 0.0) -> np.ndarray:
    """The pose at a flexion angle, interpolated in the stored sweep; with ``force_n`` > 0,
    the Lachman test's pose at that force (at the test's own flexion), where the plan
    stored it."""
    test = curves.lachman
    if force_n > 0.0 and test.coordinates:
        return _engine_q(lambda key: np.interp(force_n, test.force_n, test.coordinates[key]), side)
    return _engine_q(lambda key: curves.along(curves.coordinates[key], flexion_deg), side)


class PlanScene:
    """A plan result with the geometry it needs, from the knees the plan carries."""

    def __init__(self, plan: PlanResult):
        self.plan = plan
        self.candidates = plan.candidates
        self.by_id = {c.id: c for c in self.candidates}
        self._graft_paths: dict[str, dict] = {}

    @cached_property
    def intact(self) -> KneeModel:
        return compile_model(loads_spec(self.plan.knees["intact"]))

    @cached_property
    def injured(self) -> KneeModel:
        return compile_model(loads_spec(self.plan.knees["injured"]))

    def _paths(self, knee_bundles) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per bundle: femoral points (fixed) and tibial-frame points, in order along the path."""
        out = {}
        for b in knee_bundles:
            femur = [np.array(b.femur_mm) * MM] + [np.array(v.point_mm) * MM for v in b.via if v.body == "femur"]
            tibia = [np.array(v.point_mm) * MM for v in b.via if v.body == "tibia"] + [np.array(b.tibia_mm) * MM]
            out[b.name] = (np.array(femur), np.array(tibia))
        return out

    @cached_property
    def native_paths(self):
        return self._paths(self.intact.spec.ligaments)

    def graft_paths(self, candidate_id: str):
        if candidate_id not in self._graft_paths:
            entry = self.by_id[candidate_id]
            kept = [b for b in self.intact.spec.ligaments if b.name in entry.kept_native]
            self._graft_paths[candidate_id] = {**self._paths(self.injured.spec.ligaments), **self._paths(kept),
                                               **self._paths(graft_bundles(self.intact, entry.candidate()))}
        return self._graft_paths[candidate_id]

    def segments(self, candidate_id: str | None, flexion_deg: float,
                 force_n: float = 0.0) -> dict[str, tuple[np.ndarray, tuple]]:
        """Per bundle: its polyline as segment pairs (S,2,3) in the femur frame, and its colour
        (its strain in the sweep at this angle; under a Lachman force, the unloaded strain at
        the test's flexion: the plan stores no strains under load).  ``candidate_id`` None:
        the intact reference."""
        if candidate_id is None:
            curves, paths, side = self.plan.reference.curves, self.native_paths, self.intact.spec.side
        else:
            curves, paths = self.curves(candidate_id), self.graft_paths(candidate_id)
            side = self.injured.spec.side
        pose = tibia_pose(_q(curves, flexion_deg, side, force_n))
        if force_n > 0.0 and curves.lachman.coordinates:
            flexion_deg = curves.lachman.flexion_deg
        out = {}
        for name, (femur, tibia) in paths.items():
            points = np.vstack([femur, pose.to_femur(tibia)[0]])
            pairs = np.stack([points[:-1], points[1:]], axis=1)
            out[name] = (pairs, strain_rgb(float(curves.strain_at(name, flexion_deg))))
        return out

    def curves(self, candidate_id: str | None) -> Curves:
        """A candidate's curves; ``None``: the intact reference's."""
        return self.plan.reference.curves if candidate_id is None else self.by_id[candidate_id].curves

    def tibia_pose(self, candidate_id: str | None, flexion_deg: float,
                   force_n: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Position and quaternion (w, x, y, z) of the tibia frame (under a Lachman force:
        the test's pose)."""
        curves = self.curves(candidate_id)
        side = (self.intact if candidate_id is None else self.injured).spec.side
        pose = tibia_pose(_q(curves, flexion_deg, side, force_n))
        return pose.p[0], _quaternion(pose.R[0])

    def femoral_sites(self) -> list[tuple[str, int, np.ndarray]]:
        """As ``tibial_sites``, on the femur, where the plan varies the femoral tunnel."""
        if len(self.plan.options.femoral_offsets_mm) < 2:
            return []
        return self._sites("femoral_offset_mm", lambda b: b.femur_mm)

    def tibial_sites(self) -> list[tuple[str, int, np.ndarray]]:
        return self._sites("tibial_offset_mm", lambda b: b.tibia_mm)

    def region(self, offsets_mm: list[list[float]]) -> np.ndarray:
        """Tibial offsets ([anterior, lateral] mm, as optimise's region) as points in the
        tibia frame (m): the graft's anteromedial tibial point moved by each."""
        return np.array([tunnel_point(self.intact.spec, offset) for offset in offsets_mm]) * MM

    def _sites(self, key: str, point) -> list[tuple[str, int, np.ndarray]]:
        """(candidate id, rank, tunnel site in its bone's frame) of each distinct site's best candidate."""
        best: dict[tuple, CandidateResult] = {}
        for c in self.candidates:
            site = tuple(getattr(c, key))
            if site not in best or c.rank < best[site].rank:
                best[site] = c
        return [(c.id, c.rank, np.array(point(graft_bundles(self.intact, c.candidate())[0])) * MM)
                for c in best.values()]


def _quaternion(R: np.ndarray) -> np.ndarray:
    w = np.sqrt(max(1.0 + R[0, 0] + R[1, 1] + R[2, 2], 1e-12)) / 2.0
    return np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)])
