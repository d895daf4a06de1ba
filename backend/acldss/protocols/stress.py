"""The clinical examination's stress tests as protocols: a force or a moment applied as an
examiner or an instrumented device does, flexion held, the other five coordinates free,
and the reading taken from the unloaded pose at the same flexion.

- Lachman (25 deg) and anterior drawer (90 deg): an anterior force on the posterior
  proximal tibia, read as an arthrometer does (``lachman.anterior_translation_mm``);
- posterior drawer (90 deg): the same force backwards, read as posterior translation;
- varus and valgus stress (30 deg): a moment about the tibia's anterior axis, read as the
  varus or valgus angle (Grood & Suntay's adduction, clinical sense);
- internal and external rotation (90 deg, as the dial test's 90 deg reading and the
  instrumented rotation devices): a moment about the tibia's long axis, read as the
  rotation angle.

Moments are applied as a pure couple of two forces fixed in the tibia (``ExternalLoad.
couple``), so no shear comes with them, as with a device that clamps the leg.  A left
knee is stored as the mirror image of a right one (``readout.MIRRORED``): a moment's
axis and a rotation's reading turn sign with it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial

import numpy as np
from pydantic import BaseModel

from ..knee.forces import ExternalLoad
from ..knee.model import KneeModel
from .lachman import ANTERIOR, anterior_translation_mm
from .poses import check_levels, loaded_poses
from .readout import KneeState, knee_states

ADDUCTION, INTERNAL_ROTATION = 4, 5
AXES = {"anterior": ANTERIOR, "long": np.array([0.0, 1.0, 0.0])}  # tibia frame


@dataclass(frozen=True)
class StressTest:
    """One kind of test: what is applied (``load``: "force" in N or "moment" in N m, along
    or about ``axis`` in the tibia frame of a right knee, ``sense`` +1 or -1) and what is
    read (``reading``, in ``unit``)."""

    kind: str
    load: str
    axis: str
    sense: float
    flexion_deg: float
    reading: str
    unit: str

    @property
    def pulls_anterior(self) -> bool:
        """A Lachman or anterior drawer: what a reconstruction must restore."""
        return self.load == "force" and self.sense > 0

    @property
    def magnitude_field(self) -> str:
        return "force_n" if self.load == "force" else "moment_nm"

    def load_at(self, model: KneeModel, magnitude: float | np.ndarray) -> ExternalLoad:
        direction = self.sense * AXES[self.axis]
        if self.load == "force":
            return ExternalLoad(model.load_point, direction, magnitude)
        mirror = -1.0 if model.spec.side == "left" else 1.0
        return ExternalLoad.couple(mirror * direction, magnitude)

    def read(self, model: KneeModel, q0: np.ndarray, q: np.ndarray) -> float:
        """The test's reading at ``q`` from the unloaded ``q0``, positive in the test's sense."""
        if self.load == "force":
            return self.sense * anterior_translation_mm(model, q0, q) + 0.0  # no -0.0 at zero load
        mirror = -1.0 if model.spec.side == "left" else 1.0
        coordinate = ADDUCTION if self.axis == "anterior" else INTERNAL_ROTATION
        return float(self.sense * mirror * np.degrees(q[coordinate] - q0[coordinate])) + 0.0


TESTS = {t.kind: t for t in (
    StressTest("lachman", "force", "anterior", 1.0, 25.0, "anterior_translation_mm", "mm"),
    StressTest("anterior_drawer", "force", "anterior", 1.0, 90.0, "anterior_translation_mm", "mm"),
    StressTest("posterior_drawer", "force", "anterior", -1.0, 90.0, "posterior_translation_mm", "mm"),
    StressTest("varus_stress", "moment", "anterior", 1.0, 30.0, "rotation_deg", "deg"),
    StressTest("valgus_stress", "moment", "anterior", -1.0, 30.0, "rotation_deg", "deg"),
    StressTest("internal_rotation", "moment", "long", 1.0, 90.0, "rotation_deg", "deg"),
    StressTest("external_rotation", "moment", "long", -1.0, 90.0, "rotation_deg", "deg"),
)}
# the load levels a simulated test reads when none are given: a KT-1000's forces, and
# moments up to the 10 N m of instrumented varus-valgus and 5 N m of rotation devices
DEFAULT_LEVELS = {"force": (0.0, 30.0, 67.0, 89.0, 134.0), "moment": (0.0, 2.5, 5.0, 7.5, 10.0)}
ROTATION_LEVELS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)  # N m


def default_levels(test: StressTest) -> tuple[float, ...]:
    return ROTATION_LEVELS if test.axis == "long" else DEFAULT_LEVELS[test.load]


def stress_poses(model: KneeModel, test: StressTest, flexion_deg: float, levels: list[float],
                 guess: tuple[np.ndarray, list[np.ndarray]] | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """The unloaded pose and the pose at each of the test's load levels."""
    return loaded_poses(model, flexion_deg, levels, partial(test.load_at, model), guess)


class StressPoint(KneeState):
    load: float  # N or N m, as the test's ``load_unit`` says
    reading: float  # mm or deg, positive in the test's sense


class StressResult(BaseModel):
    kind: str
    flexion_deg: float
    load_unit: str
    reading: str
    reading_unit: str
    elapsed_s: float
    points: list[StressPoint]

    def readings(self) -> list[float]:
        return [p.reading for p in self.points]


def simulate(model: KneeModel, kind: str, flexion_deg: float | None = None, levels=None) -> StressResult:
    """One stress test on ``model`` (quasi-static): its reading at each load level."""
    started = time.perf_counter()
    test = TESTS[kind]
    flexion = test.flexion_deg if flexion_deg is None else float(flexion_deg)
    values = check_levels(default_levels(test) if levels is None else levels, "levels")
    q0, poses = stress_poses(model, test, flexion, values)
    states = knee_states(model, np.array(poses), test.load_at(model, np.array(values)))
    points = [StressPoint(load=level, reading=test.read(model, q0, q), **state)
              for level, q, state in zip(values, poses, states, strict=True)]
    return StressResult(kind=kind, flexion_deg=flexion, load_unit="N" if test.load == "force" else "N m",
                        reading=test.reading, reading_unit=test.unit, elapsed_s=time.perf_counter() - started,
                        points=points)

