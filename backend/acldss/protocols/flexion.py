"""Passive flexion-extension: flexion driven, the other five coordinates free, no load
but gravity and muscle tone; each angle's equilibrium starts from the previous one."""

from __future__ import annotations

import time

import numpy as np
from pydantic import BaseModel

from ..knee import equilibrium
from ..knee.kinematics import FLEXION
from ..knee.model import KneeModel
from .readout import KneeState, knee_states


class FlexionPoint(KneeState):
    flexion_deg: float
    anterior_translation_mm: float  # the tibia's coordinate, not a reading from a start pose
    internal_rotation_deg: float


class FlexionResult(BaseModel):
    elapsed_s: float
    points: list[FlexionPoint]


def passive_flexion(model: KneeModel, start_deg: float = 80.0, stop_deg: float = 0.0, step_deg: float = 1.0) -> FlexionResult:
    started = time.perf_counter()
    angles, poses = flexion_poses(model, start_deg, stop_deg, step_deg)
    points = [FlexionPoint(flexion_deg=float(angle), anterior_translation_mm=state["coordinates"]["anterior_translation_mm"],
                           internal_rotation_deg=state["coordinates"]["internal_rotation_deg"], **state)
              for angle, state in zip(angles, knee_states(model, poses), strict=True)]
    return FlexionResult(elapsed_s=time.perf_counter() - started, points=points)


def flexion_poses(model: KneeModel, start_deg: float, stop_deg: float, step_deg: float) -> tuple[np.ndarray,
                                                                                                   np.ndarray]:
    """The sweep's angles (deg) and equilibrium poses (N,6), without the read-out (a
    planner that needs arrays, not points, reads the poses itself)."""
    if step_deg <= 0:
        raise ValueError("step_deg: must be positive")
    for name, value in (("start_deg", start_deg), ("stop_deg", stop_deg)):
        if not -5.0 <= value <= 120.0:
            raise ValueError(f"{name}: must lie between -5 and 120 deg")
    count = int(round(abs(stop_deg - start_deg) / step_deg)) + 1
    angles = np.linspace(start_deg, stop_deg, count)
    q = equilibrium.unloaded_pose(model, np.radians(angles[0]))
    poses, previous, q_before = [], angles[0], None
    for angle in angles:
        solved = None
        if q_before is not None:  # equal steps: the secant through the last two poses predicts the next
            predicted = 2.0 * q - q_before
            predicted[FLEXION] = np.radians(angle)
            solved = equilibrium.from_prediction(model, predicted)
        q_before, q = q, solved if solved is not None else equilibrium.flex_to(model, q, np.radians(previous),
                                                                                np.radians(angle))
        previous = angle
        poses.append(q)
    return angles, np.array(poses)
